"""Environments: any scenario as a Gymnasium ``Env`` (``gym``) or a ``dm_env.Environment``
(``dm``), one control step per agent step, over the runner's own closed loop.

``layout`` says what an agent gets of a scenario (its loops, observation, action limits,
reward), ``episode`` drives one run of the closed loop step by step, ``render`` draws its
state, and ``registration`` names the shipped scenarios ``ecpid/<scenario>-v0`` for
``gymnasium.make``. Importing this package imports neither Gymnasium nor dm_env.
"""
