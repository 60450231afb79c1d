"""PyBullet kitchen world, tasks, oracle, gymnasium env and the simulation node.

Importing the package registers the gymnasium env ``ICLKitchen-v0`` (lazily: the entry point is a
string, so nothing heavy is imported), so ``gymnasium.make("icl_sim_node:ICLKitchen-v0")`` works
in a fresh interpreter: gymnasium imports the module named before the colon. Gymnasium 1.x has no
plugin entry points (Farama removed them for 1.0), so this is the way to register without an
explicit import.
"""
import gymnasium

#: The gymnasium id of :class:`icl_sim_node.core.env.ICLKitchenEnv`.
ENV_ID = "ICLKitchen-v0"
#: The step limit an episode has by default: the env's own ``max_steps`` and the registered
#: ``max_episode_steps`` (gymnasium's ``TimeLimit``, which SB3 and other libraries read).
MAX_EPISODE_STEPS = 200

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="icl_sim_node.core.env:ICLKitchenEnv",
                       max_episode_steps=MAX_EPISODE_STEPS)
