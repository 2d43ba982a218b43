"""The paper's research layer: reproducing Rafati & Noelle with the plugin.

The plugin (``sb3_kwta``: SARSA, KWTAPolicy, the envs, the paper's epsilon schedules, stopping rule
and frozen test, checkpoints, the zoo bridge) never imports this package (an import-linter
contract in ``pyproject.toml`` says so and CI checks it). Here: one training run from a zoo-format
entry (:mod:`~sb3_kwta.paper.experiment`), the studies and their runner (:mod:`~sb3_kwta.paper.study`,
:mod:`~sb3_kwta.paper.control`, :mod:`~sb3_kwta.paper.ablation`), the paper's evaluation and
optima, statistics, figures, the authors'-code callbacks and the control study's test
(:mod:`~sb3_kwta.paper.callbacks`), and the ``sb3-kwta`` command line (:mod:`~sb3_kwta.paper.cli`).
It needs the ``paper`` extra: ``pip install 'sb3-kwta[paper]'``.
"""
