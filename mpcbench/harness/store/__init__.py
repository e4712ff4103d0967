"""The store: schema and migrations (`schema`), writer (`writer`), validating reader (`check`,
`reader`), the code fingerprint (`fingerprint`). Lowest stage: imports nothing else of the harness."""
