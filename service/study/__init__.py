"""The study layer: a study's schema, its expansion into cases and batches, and computing one
case. Pure Python and the solver: no SQL, no HTTP, no broker."""
