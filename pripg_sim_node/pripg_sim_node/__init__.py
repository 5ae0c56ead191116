"""pripg_sim_node: the arena simulator (MuJoCo Go2 and kinematic backends), the sim node and the
Go2 stand-in.

Importing the package registers its Gymnasium ids (as Isaac Lab registers its tasks), each with
an entry point (one env, navigation_env.NavigationEnv) and a vector entry point (the batched
vector_env.NavigationVectorEnv), so a learner builds envs by id without importing this package:

    gymnasium.make("pripg_sim_node:PriPG/KinematicArena-v0")
    gymnasium.make_vec("pripg_sim_node:PriPG/Go2Arena-v0", num_envs=8, seed=0)

make_vec's keyword arguments (seed, config=TaskConfig, render_mode, autoreset_mode,
max_episode_steps, and the backend's own) go to vector_env.make_vector_env; make's to
navigation_env.NavigationEnv. docs/gymnasium.md describes both.
"""

import gymnasium

from pripg_core.task import ENV_IDS

for _backend, _id in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=f"pripg_sim_node.navigation_env:make_{_backend}_env",
                           vector_entry_point=f"pripg_sim_node.vector_env:make_{_backend}_vector_env")
