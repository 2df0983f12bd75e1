"""Evaluation of policies on the benchmark: VIMA's protocol (spec/vima-bench.md §8) plus the MIDAS paper's suites.

- `runner.evaluate` plans, resumes and runs an evaluation and writes the results folder: its jobs (`lockstep`,
  episodes of one task stepped as one batch) run in this process, on local worker processes (`workers`) or on
  Ray actors (`ray_pool`), and every finished episode goes to the resumable log (`episode_log`);
- `policies` defines the agent interface (`Agent`, batched `BatchAgent`) and the oracle and random reference agents;
- `suites` turns a partition or suite into table cells and seeded episodes;
- `results` aggregates (Wilson intervals, level means) and writes results.json/.md/.csv and plots;
- `compare` puts result folders side by side; `backends` adapts the original VIMA-Bench; `cli` adds the commands.

Submodules are imported on use so `import midas.evaluate` costs nothing."""
