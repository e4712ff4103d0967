"""Reports regenerated from a store: `render` (report.md), `context`, `sections`, `decision`, `gp`,
`figures`, `registry` (sections contributed by studies); `compare` and `verdicts` (two stores)."""
