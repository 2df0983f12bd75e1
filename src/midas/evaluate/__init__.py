"""Evaluation of policies on the benchmark: VIMA's protocol (spec/vima-bench.md §8) plus the MIDAS paper's suites.

- `runner.evaluate` runs episodes in worker processes and writes the results folder;
- `policies` defines the agent interface (`Agent`, batched `BatchAgent`) and the oracle and random reference agents;
- `suites` turns a partition or suite into table cells and seeded episodes;
- `results` aggregates (Wilson intervals, level means) and writes results.json/.md/.csv and plots;
- `compare` puts result folders side by side; `backends` adapts the original VIMA-Bench; `cli` adds the commands.

Submodules are imported on use so `import midas.evaluate` costs nothing."""
