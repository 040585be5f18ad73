"""The paper reproduction: its scenarios, its Monte-Carlo table and the studies beyond it (``hrc reproduce``).

* :mod:`experts.reproduction.simulate`: one paper scenario for several α, with figure and metrics
  (``hrc simulate``);
* :mod:`experts.reproduction.montecarlo`: the scenario-3 conditions, runs and their summaries;
* :mod:`experts.reproduction.reproduce`: the whole reproduction, resumable (``hrc reproduce``);
* :mod:`experts.reproduction.figures`: its figures.
"""
