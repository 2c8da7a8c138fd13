"""The gymnasium environment: a thin shell around :class:`racesim.simulator.Simulator`.

Import :mod:`racesim.envs` to register it, then ``gymnasium.make("racesim/RaceCar-v0", map="stata_basement")``.
"""

from __future__ import annotations

import math
from typing import ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from localization.map import OccupancyGrid, load_map
from localization.map_search import DEFAULT_MAP
from racesim.messages import Collision, LaserScan, Odometry
from racesim.render import HumanWindow, Renderer, Scene
from racesim.simulator import SimConfig, Simulator
from racesim.world import World

COLLISION_PENALTY = 10.0
"""Reward taken away in a step in which the car hits something."""

TWIST_BOUND_FACTOR = 2.0
"""The odometry twist is clipped to this many times the car's top speed (and the yaw rate that goes with it)."""

_TIME_EPSILON = 1e-9


class RaceCarEnv(gymnasium.Env):
    """The MIT RSS racecar in a building map: lidar scans and VESC odometry in, steering and speed out.

    Every episode starts the car at rest at ``start_pose`` (or ``options["pose"]``) and runs the racesim physics
    (pymunk, 200 Hz by default) for ``1 / control_hz`` seconds per step. Import :mod:`racesim.envs` to register the
    env as ``racesim/RaceCar-v0``, or let gymnasium import it:
    ``gymnasium.make("racesim.envs:racesim/RaceCar-v0")``.

    Parameters
    ----------
    map : str, Path or OccupancyGrid
        A map name on the map search path (the package's maps, then ``$RACELAB_MAP_PATH``), a map_server
        YAML path, or a grid. Its walls are built once per env (once per map per process) and reused on reset.
    start_pose : sequence of 3 float
        Default base_link start pose ``(x, y, theta)`` in the map frame, m and rad; the car's footprint must lie in
        free cells there.
    time_limit : float
        Episode length in simulated seconds; the step that reaches it returns ``truncated=True``. The time limit is
        the env's own (no ``TimeLimit`` wrapper, no ``max_episode_steps``), so it stays right for any ``control_hz``.
    control_hz : float
        Steps per simulated second. The default, 40 Hz, is one lidar period per step. The physics rate must be a
        whole multiple of it (200 Hz physics: 40, 50, 100 or 200 Hz, ...).
    render_mode : {None, "rgb_array", "human"}
        ``"rgb_array"``: :meth:`render` returns an ``(H, W, 3)`` uint8 image of the map around the car (a
        ``render_window_m`` square), the car's footprint, the last scan's rays and returns and the particles given
        to :meth:`set_particles`. ``"human"``: the same image in a matplotlib window, refreshed on every reset and
        step (nothing is shown, and nothing fails, with a non-interactive matplotlib backend).
    sim_config : racesim.simulator.SimConfig, optional
        Physics rate, car, lidar and VESC settings (defaults: the RSS car, a Hokuyo UST-10LX, a 50 Hz VESC).
    render_window_m : float or None
        Side of the rendered window, m; None renders the whole map.

    Attributes
    ----------
    simulator : racesim.simulator.Simulator or None
        The episode's simulator (None before the first reset): ground truth, obstacles, disturbances.
    grid : OccupancyGrid
        The map.
    world : racesim.world.World
        The walls, built once per env and kept across resets; so are obstacles added with
        ``simulator.add_obstacle`` (remove them to get episodes that do not depend on the past).
    step_duration : float
        Simulated seconds per step, ``1 / control_hz``.

    Notes
    -----
    **Action** ``Box(-1, 1, (2,), float32)``:

    ====  =====================  ===========================================  ==========
    Num   Action                 Mapped to                                    Unit
    ====  =====================  ===========================================  ==========
    0     steering               ``action[0] * car.max_steering`` (0.34)      rad (+left)
    1     speed                  ``action[1] * car.max_speed`` (10)           m/s
    ====  =====================  ===========================================  ==========

    The numbers are the RSS car's. An action outside [-1, 1] is clipped and ``info["action_clipped"]`` is True; a
    NaN or infinite action raises ``ValueError`` and never reaches the physics. The car's servo and motor follow
    the command at their rate limits.

    **Observation** ``Dict(scan=Box(...), odom=Box(...))``, float32:

    =========  ======  ====================================  ================  ===============  =====
    Key        Index   Observation                           Min               Max              Unit
    =========  ======  ====================================  ================  ===============  =====
    ``scan``   0-1080  lidar range, beam ``i`` at angle      0                 ``range_max``    m
                       ``-135 deg + i * 0.25 deg`` in the                      (10)
                       laser frame (0.275 m ahead of
                       base_link)
    ``odom``   0       VESC forward speed ``vx``             ``-2 v_max``      ``2 v_max``      m/s
    ``odom``   1       VESC lateral speed ``vy`` (always 0)  ``-2 v_max``      ``2 v_max``      m/s
    ``odom``   2       VESC yaw rate ``omega``               ``-2 w_max``      ``2 w_max``      rad/s
    =========  ======  ====================================  ================  ===============  =====

    ``v_max`` is ``car.max_speed`` (10 m/s) and ``w_max = v_max tan(max_steering) / wheelbase`` (10.9 rad/s).
    The scan is the last one taken (one per step at the default rates). A ``LaserScan`` reports ``+inf`` for no
    return and ``-inf`` for a target closer than ``range_min`` (REP 117); the observation maps ``+inf`` (and NaN)
    to ``range_max`` and ``-inf`` to 0, so every observation lies in the space. The twist is the last VESC
    message's (zeros before the first one, 0.02 s into an episode), clipped to the bounds above. Ranges and the
    VESC readings are noisy as configured in ``sim_config``; the true state is in ``info``.

    **Reward**: the distance driven forward in the step, ``vx_true * step_duration`` (m, negative when
    reversing), minus :data:`COLLISION_PENALTY` (10) in a step in which the car hits a wall or an obstacle.

    **Episode end**: ``terminated`` when the car hits something during the step (the physics would let it go on);
    ``truncated`` when the simulated time reaches ``time_limit``.

    **Info** (fresh objects on every call): ``"time"`` (s), ``"ground_truth"`` (``{"pose": (3,) map-frame
    [x, y, theta], "velocity": (3,) base_link [vx, vy, omega]}``), ``"odometry_pose"`` ((3,) the VESC's
    dead-reckoned pose in the odom frame, which is the episode's start pose), ``"collisions"`` (the step's
    :class:`racesim.messages.Collision` events); from :meth:`step` also ``"action_clipped"`` (bool) and
    ``"command"`` (``{"steering": rad, "speed": m/s}`` sent to the simulator).

    **Seeding**: ``reset(seed=...)`` seeds ``self.np_random``; each reset draws the simulator's seed (its lidar and
    odometry noise streams) from it, and nothing else is random. Same seed and actions, same episode, bit for bit,
    whatever the env did before.
    """

    metadata: ClassVar[dict] = {"render_modes": ["human", "rgb_array"], "render_fps": 40}

    def __init__(
        self,
        map=DEFAULT_MAP,
        start_pose=(0.0, 0.0, 0.0),
        time_limit=60.0,
        control_hz=40.0,
        render_mode=None,
        sim_config=None,
        render_window_m=12.0,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            modes = self.metadata["render_modes"]
            raise ValueError(f"render_mode: expected None or one of {modes}, got {render_mode!r}")
        self.sim_config = SimConfig() if sim_config is None else sim_config
        if not isinstance(self.sim_config, SimConfig):
            raise TypeError(f"sim_config must be a racesim.simulator.SimConfig, got {type(sim_config).__name__}")
        if not (isinstance(time_limit, (int, float)) and math.isfinite(time_limit) and time_limit > 0):
            raise ValueError(f"time_limit: expected a positive number of seconds, got {time_limit!r}")
        substeps = self.sim_config.physics_steps_per_control(control_hz)
        if render_window_m is not None and not (
            isinstance(render_window_m, (int, float)) and math.isfinite(render_window_m) and render_window_m > 0
        ):
            raise ValueError(f"render_window_m: expected a positive number of metres or None, got {render_window_m!r}")
        self.render_mode = render_mode
        self._render_window_m = render_window_m
        self.time_limit = float(time_limit)
        self.control_hz = float(control_hz)
        self._substeps = substeps
        self.step_duration = self._substeps / self.sim_config.physics_hz
        self.metadata = {**type(self).metadata, "render_fps": self.control_hz}

        car, lidar = self.sim_config.car, self.sim_config.lidar
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        v_bound = TWIST_BOUND_FACTOR * car.max_speed
        w_bound = v_bound * math.tan(car.max_steering) / car.wheelbase
        self._twist_bound = np.array([v_bound, v_bound, w_bound], dtype=np.float32)
        self._range_max = np.float32(lidar.range_max)
        self.observation_space = spaces.Dict(
            {
                "scan": spaces.Box(0.0, lidar.range_max, shape=(lidar.num_beams,), dtype=np.float32),
                "odom": spaces.Box(-self._twist_bound, self._twist_bound, shape=(3,), dtype=np.float32),
            }
        )

        self.grid = map if isinstance(map, OccupancyGrid) else load_map(map)
        # The world is built once per env (about 0.1 s for the Stata basement); every episode reuses it.
        self.world = World(self.grid)
        self.simulator = Simulator(self.grid, self.sim_config, seed=0, start_pose=start_pose, world=self.world)
        self.start_pose = np.array(start_pose, dtype=np.float64)
        self._footprint = np.array(self.simulator.car.footprint)
        self._started = False
        self._particles = None
        self._renderer = None
        self._window = None
        self._scan = None
        self._scan_laser_pose = None
        self._odometry = None

    # ------------------------------------------------------------------ episode

    def reset(self, *, seed=None, options=None):
        """Start an episode: the car at rest at ``options["pose"]`` (default ``start_pose``), the clock at 0.

        Parameters
        ----------
        seed : int, optional
            Reseeds ``self.np_random``, from which the simulator's noise seed is drawn.
        options : dict, optional
            ``{"pose": (x, y, theta)}`` overrides the start pose for this episode.

        Returns
        -------
        observation : dict
        info : dict

        Raises
        ------
        ValueError
            For an unknown option or a pose that puts the car in a wall.
        """
        super().reset(seed=seed)
        options = {} if options is None else dict(options)
        unknown = sorted(set(options) - {"pose"})
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {unknown}; the only option is 'pose'")
        pose = options.get("pose", self.start_pose)
        self.simulator.check_pose(pose, "options['pose']")
        self.simulator.reset(pose, seed=int(self.np_random.integers(0, 2**63 - 1)))
        self._started = True
        self._scan = self.simulator.scan()
        self._scan_laser_pose = self.simulator.laser_pose()
        self._odometry = None
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info([])

    def step(self, action):
        """Send ``action`` as the steering and speed command and simulate ``step_duration`` seconds.

        Returns
        -------
        observation : dict
        reward : float
        terminated : bool
            The car hit something in this step.
        truncated : bool
            The episode reached ``time_limit``.
        info : dict

        Raises
        ------
        ValueError
            For an action that is not two finite numbers.
        RuntimeError
            Before the first :meth:`reset`.
        """
        if not self._started:
            raise RuntimeError("RaceCarEnv.step() called before reset(); call reset() to start an episode")
        try:
            action = np.array(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action: expected two numbers [steering, speed] in [-1, 1], got {action!r}") from None
        if action.shape != (2,):
            raise ValueError(f"action: expected shape (2,) [steering, speed], got shape {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(
                f"action: expected finite numbers [steering, speed] in [-1, 1], got {action.tolist()}; "
                "a NaN or infinite action is refused before it reaches the physics"
            )
        clipped = np.clip(action, -1.0, 1.0)
        car = self.sim_config.car
        report = self.simulator.command(speed=clipped[1] * car.max_speed, steering=clipped[0] * car.max_steering)

        collisions = []
        for _ in range(self._substeps):
            for event in self.simulator.step():
                if isinstance(event, LaserScan):
                    self._scan = event
                    self._scan_laser_pose = self.simulator.laser_pose()
                elif isinstance(event, Odometry):
                    self._odometry = event
                elif isinstance(event, Collision):
                    collisions.append(event)

        truth = self.simulator.ground_truth()
        terminated = bool(collisions)
        truncated = bool(self.simulator.time >= self.time_limit - _TIME_EPSILON)
        reward = float(truth.velocity[0] * self.step_duration - (COLLISION_PENALTY if terminated else 0.0))
        info = self._info(collisions, truth)
        info["action_clipped"] = bool(np.any(clipped != action))
        info["command"] = {"steering": report.steering, "speed": report.speed}
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, terminated, truncated, info

    def _observation(self):
        ranges = np.nan_to_num(self._scan.ranges, nan=self._range_max, posinf=self._range_max, neginf=0.0)
        scan = np.clip(ranges.astype(np.float32), np.float32(0.0), self._range_max)
        if self._odometry is None:
            odom = np.zeros(3, dtype=np.float32)
        else:
            twist = np.array([self._odometry.vx, self._odometry.vy, self._odometry.omega], dtype=np.float32)
            odom = np.clip(np.nan_to_num(twist), -self._twist_bound, self._twist_bound)
        return {"scan": scan, "odom": odom}

    def _info(self, collisions, truth=None):
        truth = self.simulator.ground_truth() if truth is None else truth
        odometry_pose = np.zeros(3) if self._odometry is None else self._odometry.pose.copy()
        return {
            "time": float(self.simulator.time),
            "ground_truth": {"pose": truth.pose.copy(), "velocity": truth.velocity.copy()},
            "odometry_pose": odometry_pose,
            "collisions": list(collisions),
        }

    # ---------------------------------------------------------------- rendering

    def set_particles(self, particles):
        """Particles ``(N, 3)`` (map-frame ``[x, y, theta]``) to draw in later frames; None draws none."""
        if particles is None:
            self._particles = None
            return
        particles = np.array(particles, dtype=np.float64)
        if particles.ndim != 2 or particles.shape[1] != 3:
            raise ValueError(f"particles: expected an (N, 3) array of [x, y, theta], got shape {particles.shape}")
        self._particles = particles[np.all(np.isfinite(particles), axis=1)]

    def render(self):
        """The current frame: an ``(H, W, 3)`` uint8 array in ``"rgb_array"`` mode; None in ``"human"`` mode."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "RaceCarEnv.render() called without a render mode; pass render_mode='rgb_array' or 'human' to "
                "gymnasium.make or RaceCarEnv"
            )
            return None
        if not self._started:
            raise RuntimeError("RaceCarEnv.render() called before reset(); call reset() first")
        if self.render_mode == "human":
            if self._window is None:
                self._window = HumanWindow(fps=self.metadata["render_fps"])
            if not self._window.available():  # headless: do not draw frames nobody can see
                return None
        if self._renderer is None:
            self._renderer = Renderer(self.grid, window_m=self._render_window_m)
        scene = Scene(
            pose=self.simulator.ground_truth().pose,
            footprint=self._footprint,
            scan=self._scan,
            laser_pose=self._scan_laser_pose,
            particles=self._particles,
        )
        frame = self._renderer.rgb(scene)
        if self.render_mode == "rgb_array":
            return frame
        self._window.show(frame)
        return None

    def close(self):
        """Close the render window, if any; safe to call more than once."""
        if self._window is not None:
            self._window.close()
            self._window = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
