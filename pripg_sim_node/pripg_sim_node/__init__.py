"""pripg_sim_node: the arena simulator (MuJoCo Go2 and kinematic backends), the sim node and the
Go2 stand-in.

Importing the package registers its Gymnasium vector env ids (as Isaac Lab registers its tasks),
so a learner builds envs by id without importing this package:

    gymnasium.make_vec("pripg_sim_node:PriPG/Go2Arena-v0", num_envs=8, seed=0)

make_vec's keyword arguments (seed, config=TaskConfig, and the backend's own) go to
vector_env.make_vector_env.
"""

import gymnasium

from pripg_core.task import ENV_IDS

for _backend, _id in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=None,
                           vector_entry_point=f"pripg_sim_node.vector_env:make_{_backend}_vector_env")
