"""Analysis of recorded runs: the run-directory reader (`rundir`), run summaries
(`summary`), FDI scoring (`fdi_score`), offline re-analysis (`reanalyze`) and the
diagnosis threshold calibration (`calibrate_fdi`)."""
