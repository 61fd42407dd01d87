"""Fault campaigns: sampled and gridded fault sets run at scale, a results table, figures.

    ./env.sh python -m sinus_bringup.campaign run campaigns/smoke.yaml --out DIR \\
        [--scheduler tcp://HOST:8786] [--workers N] [--engine batch|ros] [--domains N]
    ./env.sh python -m sinus_bringup.campaign summary DIR
    ./env.sh python -m sinus_bringup.campaign report DIR --out FIG_DIR

`spec` reads and validates a campaign file, `plan` turns it into runs (reproducible from
the file and its seed), `execute` runs one on an engine as table rows, `runner` drives
them on Dask (or through the graph) with progress and resume, `table` is the Parquet
table and its journal, `summary` the rates, `figures` the report.
"""
