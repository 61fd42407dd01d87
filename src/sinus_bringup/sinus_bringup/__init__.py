"""Orchestration, recording, analysis, reports and benchmarks of the sinus teleoperation
workspace, by job:

- `run/`: one scenario run of the whole graph (options, node parameters, launching,
  interventions and the injector node, the stop protocol, the coordinator `Run`);
- `record/`: the recorder node, rosbag2 MCAP reading and writing (`bag_io`), the player;
- `analysis/`: the run-directory reader (`rundir`), run summaries, FDI scoring,
  offline re-analysis and threshold calibration;
- `reports/`: figures and the index page of recorded runs;
- `bench/`: the FDI / FTC, speed and reliability benchmarks;
- `batch` (the in-process engine) and `scenario_files` (the scenario catalogue, shared
  by the orchestration, the engine and the benchmarks).

The top-level modules `scenario`, `play`, `reanalyze`, `report`, `benchmark`,
`calibrate_fdi` and `demo` are the commands (`python -m sinus_bringup.<command>`): each
holds its command line and delegates to the subpackages.
"""
