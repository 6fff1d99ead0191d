"""drl_agents: deep-RL agents (PPO+IL, PPO-CMA+IL) walking with a transfemoral prosthesis.

Importing the package registers the gymnasium ids:

* ``drl_agents/TransfemoralWalk-v0``: reference-state initialisation at a random phase;
* ``drl_agents/TransfemoralWalkFixedStart-v0``: the reference pose at phase 0.

Both end at :data:`drl_agents.env.MAX_EPISODE_S` (2000 control steps).
"""

import gymnasium

_STEPS = 2000  # MAX_EPISODE_S / CONTROL_DT_S, kept literal so that this import stays light

gymnasium.register(id="drl_agents/TransfemoralWalk-v0", entry_point="drl_agents.env:TransfemoralWalkEnv",
                   max_episode_steps=_STEPS, kwargs={"init": "reference"})
gymnasium.register(id="drl_agents/TransfemoralWalkFixedStart-v0",
                   entry_point="drl_agents.env:TransfemoralWalkEnv",
                   max_episode_steps=_STEPS, kwargs={"init": "fixed"})
