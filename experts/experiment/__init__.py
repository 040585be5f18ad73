"""Experiment tooling shared by the reproduction and the training pipeline.

* :mod:`experts.experiment.runner`: a parallel, deterministic and resumable job runner (process pool or Ray);
* :mod:`experts.experiment.stats`: confidence intervals and tests for Monte-Carlo results;
* :mod:`experts.experiment.version`: the code version recorded with every stored result.
"""
