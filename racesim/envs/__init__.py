"""Gymnasium environments of the racesim simulator.

Importing this package registers them (gymnasium only knows an env once the module registering it is imported)::

    import gymnasium
    import racesim.envs  # noqa: F401  (registers racesim/RaceCar-v0)

    env = gymnasium.make("racesim/RaceCar-v0", map="stata_basement", render_mode="rgb_array")

or, without the import, let gymnasium import the package: ``gymnasium.make("racesim.envs:racesim/RaceCar-v0")``.

``racesim/RaceCar-v0`` is :class:`racesim.envs.race_car_env.RaceCarEnv`, registered through a string entry point
so that importing this package does not import the simulator. Episodes end by the env's own ``time_limit``
(simulated seconds, 60 by default): no ``max_episode_steps`` and no ``TimeLimit`` wrapper.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

RACE_CAR_ENV_ID = "racesim/RaceCar-v0"

if RACE_CAR_ENV_ID not in registry:  # importing twice (a reload) must not re-register and warn
    register(id=RACE_CAR_ENV_ID, entry_point="racesim.envs.race_car_env:RaceCarEnv")

__all__ = ["RACE_CAR_ENV_ID"]
