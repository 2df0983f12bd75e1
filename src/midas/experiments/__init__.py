"""Experiments: the paper's comparison rows, and the demo, as one pipeline over a *scale* plus a *row*.

A scale (`experiments/NAME.yaml`: data, training, evaluation) is what every row on it shares; a row
(`experiments/configs/NAME.yaml`) changes only what the paper varies. The modules, each one idea and each importing
only the ones above it in this list:

- `catalog`: the typed scale and row, where a row's data and run folders are, its training config (every key
  checked when it is read, before any work);
- `plan`: what a run would do and what is on disk (`experiment plan` / `list`; no torch);
- `run`: the pipeline, data -> train -> evaluate, resumable and timed per stage, and `experiment run`;
- `reports`: finished rows side by side (`experiment report`);
- `release`: a row's checkpoint published with its model card (`experiment release`);
- `demo`: `midas demo`, the pipeline on the packaged `demo.yaml` scale plus its own steps (the random and oracle
  floors, the released checkpoint's table, the HTML report);
- `cli`: the `midas experiment` verbs."""
