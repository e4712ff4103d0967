"""The benchmark harness: suite -> cells -> store -> report and selection.

`suites` (suite files), `cells` (the cell spec and the module-level cell function), `runner`
(submits cells through an executor, writes the store), `store` (runs.csv, per-run records,
lock, resume), `report`, `select`, `compare`; `schema` is the store's contract.
"""
