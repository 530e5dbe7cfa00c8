"""The evaluation harness: runs controllers (:mod:`agents`) in the environment (:mod:`robotenv`).

A layer above both packages, one job per module:

* :mod:`harness.runner`: one closed-loop episode (:func:`~harness.runner.run_episode`,
  :class:`~harness.runner.EpisodeTask`, :func:`~harness.runner.run_task`).
* :mod:`harness.sweep`: many episodes serially, in worker processes or as Ray tasks; clean stop
  on SIGINT/SIGTERM.
* :mod:`harness.storage`: the output folder (manifest, one atomic record per episode, resume
  keys, staging).
* :mod:`harness.report`: summary, markdown table, ``episodes.csv``.
* :mod:`harness.figures`: figures and animations of recorded episodes.
* :mod:`harness.evaluation`: a whole evaluation (:func:`~harness.evaluation.evaluate`).
* :mod:`harness.criteria`: what a successful episode is (:class:`~harness.criteria.SuccessCriteria`,
  issue #10's thresholds) and the Wilson interval of a success rate.
* :mod:`harness.suite_eval`: evaluation over a suite split and robustness sweeps;
  :mod:`harness.suite_report` and :mod:`harness.robustness` its tables and figure;
  :mod:`harness.suite_cli` its command-line options.
* :mod:`harness.paper`: the paper's claims per variant, Table 1 and its reproduction;
  :mod:`harness.stats`: the intervals over episodes and the verdict rule it uses;
  :mod:`harness.readme`: the README section generated from its output.
* :mod:`harness.cli`: the command line (``python -m harness``, ``robotenv-evaluate``);
  :mod:`harness.args`: the argument checks it shares with the paper's command line.

Submodules are imported on use; ``import harness`` alone loads nothing heavy.
"""
