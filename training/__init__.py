"""Learning on the payload task: imitation of the GNE expert, RL, deployment and evaluation.

Modules (one concept each):

* :mod:`training.episodes`: the distribution of randomised episodes (seed → scenario, α, β, human) and the
  closed-loop rollout that records observations, actions, expert labels and solver statistics;
* :mod:`training.dataset`: sharded, resumable, parallel generation of expert demonstrations as a Minari
  dataset (``hrc dataset``); :mod:`training.data`: demonstrations as training arrays;
* :mod:`training.architecture`, :mod:`training.policy`, :mod:`training.set_policy`: the α-conditioned policies
  (an MLP, or a permutation-invariant set encoder over the obstacles) and their checkpoints;
* :mod:`training.bc` (``hrc train``), :mod:`training.dagger` (``hrc dagger``),
  :mod:`training.symmetry` (the planar augmentation);
* :mod:`training.rl`: PPO on the native vector env (``hrc ppo``), Stable-Baselines3 baselines (``hrc sb3``);
* :mod:`training.human`: the game's human side distilled into the environments' learned human;
* :mod:`training.evaluate`: closed-loop evaluation against the expert on held-out seeds (``hrc evaluate``);
* :mod:`training.deploy`: one ``act(obs)`` runtime per export format; :mod:`training.pretrained`: the shipped
  policies (:func:`load_pretrained`);
* :mod:`training.cli`: the ``hrc`` command line.

Importing this package imports no torch: ``load_pretrained("robot")`` runs on numpy alone.
"""

from training.pretrained import PRETRAINED, load_pretrained

__all__ = ["PRETRAINED", "load_pretrained"]
