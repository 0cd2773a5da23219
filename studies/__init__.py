"""The paper's studies: configurations A-E (Table 3), the market-penetration sweep (Table 4),
the results document and the SUMO side-by-side comparison; ROS-free, on top of `platoon`.

Each study runs a corridor scenario once per (case, seed), booking the fuel with and without
the drag reduction in the same run, and keeps every run's measures (the per-seed points of the
paper's scatter plots, Figures 2-4).

- `cases`: what is run (`Case`, `Task`, `task_config`), the defaults and the paper's numbers;
- `study`: what it gives (`RunResult`, `Study`) and its JSON file (`study.json`);
- `runner`: the worker pool and the progress bar (`configuration_study`, `penetration_sweep`);
- `tables`: means, % changes and fits; `outputs`: Markdown and CSV; `figures`: the PNGs;
- `cli`: `platoon study` (and `python -m studies.experiments`); `check`: `platoon study check`;
- `report`: `platoon report` (docs/results.md);
- `sumo_tools`, `sumo_network`, `sumo_export`, `sumo_run`: the same corridor in Eclipse SUMO.
"""
