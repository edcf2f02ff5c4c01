"""Console tools of lerobot-lpaf (declared in pyproject.toml ``[project.scripts]``).

- ``lpaf-record`` (:mod:`.record`, the CLI): scripted-expert episodes with a reference global camera, auxiliary
  global cameras rendered at the same instant and a wrist camera, into a LeRobotDataset v3 +
  ``meta/lpaf_cameras.json``; its options (:mod:`.record_args`), what shapes the data (:mod:`.record_settings`),
  the recording log and append checks (:mod:`.record_dataset`) and the recording loop (:mod:`.record_loop`).
- ``lpaf-sweep`` (:mod:`.sweep`): closed-loop success of one or several policies over a grid of global-camera
  viewpoints (any pose dimension) and over random remounts, through lerobot-eval's rollout code
  (:mod:`.evaluation`); resumable results (:mod:`.sweep_store`), Wilson intervals, tables (:mod:`.sweep_report`)
  and plots (:mod:`.sweep_plots`).
- ``lpaf-offline-error`` (:mod:`.offline_error`), ``lpaf-heatmap`` (:mod:`.heatmap`).
- ``lpaf-reproduce`` (:mod:`.reproduce`, the CLI): the experiment's plan (:mod:`.experiment_plan`), the parts
  that carry it out through the other tools (:mod:`.experiment_parts`), the report (:mod:`.experiment_report`),
  ``--publish`` (:mod:`.experiment_publish`) and ``--ship`` (:mod:`.ship`).
- ``lpaf-combine`` (:mod:`.combine`, the CLI): several training seeds of one lpaf-reproduce experiment read,
  checked and combined with layout-bootstrap intervals (:mod:`.multiseed`), their tables and plot
  (:mod:`.multiseed_report`), published with lpaf-reproduce's ``--publish`` helpers.

Shared helpers: :mod:`.stats` (Wilson score interval, bootstrap over layouts), :mod:`.io` (atomic writes), :mod:`.dataset_store`
(crash-safe episode commits into a LeRobotDataset, repair and append checks, used by lpaf-record),
:mod:`.loading` (a policy and its processors from a checkpoint), :mod:`.batches` (dataset items as model inputs).
Nothing is imported here, so ``import lerobot_lpaf.tools.<tool>`` stays light.
"""
