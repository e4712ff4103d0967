"""Running cells: the cell function (`cells`, `crosscheck_cell`), timing isolation (`pinning`,
`timing`), executors (`executors`: serial, `process_pool`, `dask_executor` / `dask_worker`) and the
bench loop that writes the store (`runner`)."""
