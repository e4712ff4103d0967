"""The optimal-control problem and its compiled hot path: `nlp` (the one OCP, its transcription),
`stages` (per-stage compiled functions and condensing), `codegen` (C generation and the compile cache)."""
