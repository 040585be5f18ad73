"""Imitation of the GNE expert: demonstrations, a fast α-conditioned torch policy, BC, DAgger, evaluation.

Modules (one concept each):

* :mod:`training.episodes`: the distribution of randomised episodes (seed → scenario, α, β, human) and the
  closed-loop rollout that records observations, actions, expert labels and solver statistics;
* :mod:`training.dataset`: sharded, resumable, parallel generation of expert demonstrations as a Minari
  dataset (``hrc dataset``);
* :mod:`training.data`: demonstrations as training arrays, read back from Minari;
* :mod:`training.policy`: the MLP policy, its checkpoints, TorchScript export and the numpy ``act(obs)``;
* :mod:`training.bc`: behaviour cloning (``hrc train``);
* :mod:`training.dagger`: DAgger (``hrc dagger``);
* :mod:`training.evaluate`: closed-loop evaluation against the expert on held-out seeds (``hrc evaluate``);
* :mod:`training.symmetry`: the planar rotation/reflection symmetry used to augment behaviour cloning;
* :mod:`training.sb3`: behaviour cloning of a stable-baselines3 PPO actor for RL fine-tuning.
"""
