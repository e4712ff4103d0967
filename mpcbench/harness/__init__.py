"""The benchmark harness, one sub-package per stage of the data flow.

``plan`` (suite files -> cell specs) -> ``run`` (cells executed, timed, cross-checked) ->
``store`` (runs.csv, per-run records, schema and migrations, provenance) -> ``select`` (the rule,
the pick, ``deployment.toml`` written and read back) -> ``report`` (report.md, figures, the
comparison of two stores). ``store`` is the contract every stage speaks, so it sits lowest: a
module imports only from its own stage and the stages listed before it (store, plan, run, select,
report); ``tools/import_graph.py`` checks this. Studies (``mpcbench.studies``) use the harness,
never the reverse; their report sections come in through ``report.registry``. The records the
stages hand each other (cell spec, cross-check spec, cell outcome) are in ``records``, below them all.
"""
