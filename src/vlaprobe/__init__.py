"""vlaprobe: what does a frozen robot policy already know about success, and can it choose better actions?

The package behind the Snakemake workflow (every rule's script calls one function here) and the ``vlaprobe``
command line. Its parts, by role, bottom layer first (a module imports only its own layer or those below;
``tests/test_conventions.py`` walks every import):

- ``storage``: the artifacts on disk: checksummed Parquet, Arrow <-> NumPy without pandas, atomic outputs,
  the column contracts between stages, PNG frame cells, identity records, the DAG's path layout and the
  per-episode journals that let a job resume.
- ``runtime``: how a job process starts (its log, the allocator) and bounds torch's threads.
- ``seeds``, ``targets``, ``stats``, ``hub``, ``encoders``: the seed scheme, the Monte-Carlo value target,
  the statistics of the online tables, local model files, and the packaged EfficientNet-Lite0.
- ``sim``: the real LIBERO simulator with exact snapshots; ``vla``: LeRobot's Pi0.5 and SmolVLA models;
  ``learned``: the imitation policy the DAG trains; ``policies``: scripted experts and the policy protocol.
- ``episodes`` (job settings, episode start, journals), ``rollouts`` (rollout shards), ``lerobot_dataset``
  (export and import), ``preflight`` (a VLA's greedy check before any policy job).
- ``backbones`` (the feature-extractor registry) and ``features`` (feature and goal-swap shards).
- ``probes``: seeded splits, the grouped-CV ridge probe, probe jobs and the shortcut controls
  (``probes.shortcuts``: matched pairs, label shuffle, goal swaps; ``controls`` is their stable public name).
- ``online``: best-of-K selection (strategies, branch pool, jobs, the merge), the regime screen, the rescue
  branches and the scorer diagnostic.
- ``reporting``: the paper's tables, plots, videos, filmstrips and the run summary.
- ``config``: the schema (package data), checks, job parameters and resources; ``cli``: the commands.

Importing the package sets ``MUJOCO_GL=egl`` where it is unset, so that headless rendering works on a
machine without a display (it must be set before MuJoCo is first imported); it changes nothing else.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.2.0"
