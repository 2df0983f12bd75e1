"""The benchmark scripts (benchmarks/README.md lists them): each runs as `python benchmarks/NAME.py` from a checkout,
and imports as `benchmarks.NAME` (tests do); what they share is in `benchmarks.common`."""
