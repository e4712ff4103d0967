"""The benchmark harness: suite -> cells -> store -> report and selection.

`suites` (suite files), `expand` (suite -> cell specs), `cells` (the cell spec and the
module-level cell function), `crosscheck_cell`, `runner` (submits cells through an executor,
writes the store), `executors` / `process_pool` / `dask_executor` / `dask_worker` / `pinning`
(where cells run), `store` (runs.csv, per-run records, lock, resume), `store_reader` (the
store read back), `report` with `report_context` / `report_sections` / `report_decision` /
`figures` / `timing`, `select` and `deployment_toml`, `compare`; `schema` is the store's contract.
"""
