"""The engine behind every versioned environment: the simulation core, episode sampling and the env classes.

The public entry points are the versioned modules (:mod:`hrc_env.payload_carry_v0`,
:mod:`hrc_env.payload_carry_v1`) and the Gymnasium ids registered in :mod:`hrc_env.registration`; these
modules are what they share: the float core (``core``) and v1's changes to it (``v1``), every version's reward
(``rewards``), and the numpy-batched engine of the vector envs (``batch_core``, ``autoreset``, ``vector``,
``vector_parallel``).
"""
