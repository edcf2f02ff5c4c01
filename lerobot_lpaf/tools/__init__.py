"""Console tools of lerobot-lpaf (declared in pyproject.toml ``[project.scripts]``), a subpackage per job; each
console script is a thin CLI (its parser and ``main``) over the library functions of its package.

- :mod:`.record`: ``lpaf-record`` (:mod:`.record.cli`): scripted-expert episodes with a reference global camera,
  auxiliary global cameras rendered at the same instant and a wrist camera, into a LeRobotDataset v3 +
  ``meta/lpaf_cameras.json``; its options (:mod:`.record.args`, :mod:`.record.cameras`), what shapes the data
  (:mod:`.record.settings`), the recording log and append checks (:mod:`.record.dataset`), the recording loop
  (:mod:`.record.loop`) and crash-safe episode commits (:mod:`.record.store`).
- :mod:`.evaluate`: ``lpaf-sweep`` (:mod:`.evaluate.sweep`): closed-loop success over a grid of global-camera
  viewpoints and over random remounts through lerobot-eval's rollout code (:mod:`.evaluate.rollout`), the grid
  (:mod:`.evaluate.grid`), the remounts (:mod:`.evaluate.remount`), resumable results (:mod:`.evaluate.store`),
  tables (:mod:`.evaluate.report`) and plots (:mod:`.evaluate.plots`); ``lpaf-offline-error``
  (:mod:`.evaluate.offline_error`) and ``lpaf-heatmap`` (:mod:`.evaluate.heatmap`).
- :mod:`.experiments`: ``lpaf-reproduce`` (:mod:`.experiments.reproduce`): the plan (:mod:`.experiments.plan`),
  the parts that carry it out through the other tools (:mod:`.experiments.parts`), the report
  (:mod:`.experiments.report`), ``--publish`` (:mod:`.experiments.publish`), ``--ship`` (:mod:`.experiments.ship`)
  and provenance (:mod:`.experiments.provenance`); ``lpaf-combine`` (:mod:`.experiments.combine`): several
  training seeds combined with layout-bootstrap intervals (:mod:`.experiments.seeds`) and their tables and plot
  (:mod:`.experiments.combined_report`).
- :mod:`.common`: what several jobs use: statistics (:mod:`.common.stats`: Wilson interval, bootstrap over
  layouts), atomic writes (:mod:`.common.io`), argument helpers (:mod:`.common.cli`), the ``--appearance`` option
  of lpaf-record and lpaf-sweep (:mod:`.common.appearance`), a policy and its processors
  from a checkpoint (:mod:`.common.loading`), dataset items as model inputs (:mod:`.common.batches`).

Nothing is imported here, so ``import lerobot_lpaf.tools.<job>.<module>`` stays light.
"""
