"""Console tools of lerobot-lpaf (declared in pyproject.toml ``[project.scripts]``).

- ``lpaf-record`` (:mod:`.record`): scripted-expert episodes with a reference global camera, auxiliary global
  cameras rendered at the same instant and a wrist camera, into a LeRobotDataset v3 + ``meta/lpaf_cameras.json``.
- ``lpaf-sweep`` (:mod:`.sweep`): closed-loop success of one or several policies over a grid of global-camera
  viewpoints (any pose dimension) and over random remounts, through lerobot-eval's rollout code
  (:mod:`.evaluation`); resumable results (:mod:`.sweep_store`), Wilson intervals, tables (:mod:`.sweep_report`)
  and plots (:mod:`.sweep_plots`).
- ``lpaf-offline-error`` (:mod:`.offline_error`), ``lpaf-heatmap``.
- ``lpaf-reproduce`` (:mod:`.reproduce`, the CLI): the experiment's plan (:mod:`.experiment_plan`), the parts
  that carry it out through the other tools (:mod:`.experiment_parts`), the report (:mod:`.experiment_report`),
  ``--publish`` (:mod:`.experiment_publish`) and ``--ship`` (:mod:`.ship`).

Shared helpers: :mod:`.stats` (Wilson score interval), :mod:`.io` (atomic writes), :mod:`.dataset_store`
(crash-safe episode commits into a LeRobotDataset, repair and append checks, used by lpaf-record).
Nothing is imported here, so ``import lerobot_lpaf.tools.<tool>`` stays light.
"""
