"""The engine behind every versioned environment: the simulation core, episode sampling and the env classes.

The public entry points are the versioned modules (:mod:`hrc_env.payload_carry_v0`) and the Gymnasium ids
registered in :mod:`hrc_env.registration`; these modules are what they share.
"""
