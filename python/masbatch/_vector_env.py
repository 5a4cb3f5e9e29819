"""The Gymnasium 1.x-style vector environment over one batched C++ environment."""

import enum

import numpy as np

from . import _masbatch
from ._spaces import box

_U64 = 1 << 64


class AutoresetMode(enum.Enum):
    """Gymnasium 1.x's autoreset modes (gymnasium.vector.AutoresetMode where importable)."""

    NEXT_STEP = "NextStep"
    SAME_STEP = "SameStep"
    DISABLED = "Disabled"


def _same_step():
    try:
        from gymnasium.vector import AutoresetMode as GymnasiumAutoresetMode
    except ImportError:
        return AutoresetMode.SAME_STEP
    return GymnasiumAutoresetMode.SAME_STEP


def _next_seed(seed):
    """SplitMix64's step: the seed an unseeded reset() uses after the one before it."""
    z = (seed + 0x9E3779B97F4A7C15) % _U64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) % _U64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) % _U64
    return z ^ (z >> 31)


def _checked_seed(seed):
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(
            f"seed: expected an int in [0, 2**64), got {seed!r}; one seed keys every "
            "agent's random draws (agent i's come from the counter (agent i, ...))"
        )
    if not 0 <= int(seed) < _U64:
        raise ValueError(f"seed: expected an int in [0, 2**64), got {seed}")
    return int(seed)


class VectorEnv:
    """num_envs agents of one environment, stepped together (Gymnasium's VectorEnv API).

    reset(seed=None) -> (obs, info)
    step(actions) -> (obs, reward, terminated, truncated, info)

    Arrays: obs (num_envs, obs_dim) float32, reward (num_envs,) float32, terminated and
    truncated (num_envs,) bool. They are read-only numpy views of the simulator's buffers
    (the flags: of bool buffers the step fills from the simulator's float flags),
    the same array objects after every step, overwritten by the next step() or reset():
    ``obs.copy()`` what you keep (a replay buffer, a trajectory). Nothing is copied on the
    way out; obs has strides (4, 4 * ld), ld being num_envs rounded up to 16.

    Autoreset happens in the same step (metadata["autoreset_mode"] is SAME_STEP): where an
    episode ended (terminated or truncated), obs already holds the next episode's first
    observation and info holds what it ended with:

    - info["final_obs"] (num_envs, obs_dim): the observation the step reached, meaningful
      where info["_final_obs"] (the done mask) is set (Gymnasium's object array of None and
      arrays is replaced by this one float array and its mask);
    - info["episode"]: {"r": return, "l": length} and the environment's own episode metrics
      (the car's speeds and distances), meaningful where info["_episode"] is set (elsewhere
      "r" and "l" hold the running episode's totals so far): Gymnasium's
      RecordEpisodeStatistics keys without its "t", all float32 views ("l" holds whole
      numbers);
    - info["faulted"]: a numerical fault (a NaN action or state) ended the episode; it is
      also truncated, its reward is 0, and fault_count grows;
    - info["success"]: the episode ended at the task's goal without failing on that step
      (environments that have one).

    Actions are (num_envs, act_dim) float32 in [-1, 1] (the tanh policy's range; each
    environment maps them to its native bounds, metadata["action_low" / "action_high"], and
    clips values outside). Any strides are accepted; env.action_buffer is the feature-major
    array step() reads, and passing it (after writing into it) copies nothing.
    """

    def __init__(self, name, num_envs, seed=0, role="train", **config):
        # What int() would quietly truncate or pybind11 refuse without a word of why.
        if isinstance(num_envs, (bool, np.bool_)) or not isinstance(num_envs, (int, np.integer)):
            raise TypeError(f"num_envs: expected an integer, got {num_envs!r}")
        if num_envs < 1:
            raise ValueError(f"num_envs: must be >= 1, got {num_envs}")
        config = {k: v.item() if isinstance(v, np.generic) else v for k, v in config.items()}
        for key, value in config.items():
            if isinstance(value, int) and not isinstance(value, bool) and not -(1 << 63) <= value < (1 << 63):
                raise ValueError(f"{name}.{key}: {value} is outside the 64-bit integers a key holds")
        self._core = _masbatch.EnvCore(name, int(num_envs), role, config)
        spec = self._core.spec
        self.name = name
        self.num_envs = self._core.num_envs
        self.obs_dim, self.act_dim = spec.obs_dim, spec.act_dim
        self.single_observation_space = box(-np.inf, np.inf, (spec.obs_dim,))
        self.single_action_space = box(-1.0, 1.0, (spec.act_dim,))
        self.observation_space = box(-np.inf, np.inf, (self.num_envs, spec.obs_dim))
        self.action_space = box(-1.0, 1.0, (self.num_envs, spec.act_dim))
        self.metadata = {
            "autoreset_mode": _same_step(),
            "max_episode_steps": spec.max_episode_steps,
            "action_low": np.array(spec.action_low, dtype=np.float32),
            "action_high": np.array(spec.action_high, dtype=np.float32),
            "episode_metrics": list(spec.episode_metrics),
            "has_success": spec.has_success,
        }
        self._views = self._core.views()
        self._metrics = self._views["metrics"]
        self._has_success = spec.has_success
        self._seed = _checked_seed(seed)
        self._resets = 0
        self.closed = False

    @property
    def unwrapped(self):
        return self

    @property
    def action_buffer(self):
        """(num_envs, act_dim) float32, writable: the feature-major array step() reads.
        ``env.step(env.action_buffer)`` after writing into it copies nothing."""
        return self._views["actions"]

    @property
    def fault_count(self):
        """Episodes a numerical fault ended since the first reset()."""
        return self._core.fault_count

    def _require_open(self, what):
        if self.closed:
            raise RuntimeError(f"{what}() on a closed {self.name} VectorEnv")

    def reset(self, *, seed=None, options=None):
        """Starts every agent's first episode. seed keys all agents' random draws; None uses
        make()'s seed on the first reset and a new seed derived from the last one after."""
        self._require_open("reset")
        if options:
            raise ValueError(f"reset: options are not supported, got {options!r}")
        if seed is None:
            seed = self._seed if self._resets == 0 else _next_seed(self._seed)
        self._seed = _checked_seed(seed)
        self._resets += 1
        self._core.reset(self._seed)
        return self._views["obs"], {}

    def step(self, actions):
        self._require_open("step")
        if not isinstance(actions, np.ndarray):
            actions = np.asarray(actions)
        self._core.step(actions)
        v = self._views
        done = v["done"]
        episode = {"r": v["episode_return"], "l": v["episode_length"]}
        episode.update(self._metrics)
        info = {
            "final_obs": v["final_obs"],
            "_final_obs": done,
            "episode": episode,
            "_episode": done,
            "faulted": v["faulted"],
        }
        if self._has_success:
            info["success"] = v["success"]
        return v["obs"], v["reward"], v["terminated"], v["truncated"], info

    def close(self):
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __repr__(self):
        return f"masbatch.VectorEnv({self.name!r}, num_envs={self.num_envs})"


def make(name, num_envs, seed=0, role="train", **config):
    """A VectorEnv of num_envs agents of a registered environment (masbatch.env_names()).

    role: "train", or "eval" for the environment a run is evaluated in (the car: Town02's
    test routes instead of Town01's training routes; the others are the same either way).
    config: the environment's keys (masbatch.env_params(name)), as keyword arguments, e.g.
    make("toyhop", 1024, episode_steps=50). A wrong key or value raises ValueError with the
    message a TOML config gets, e.g. "toyhop.episode_steps: must be an integer in [1, ...]".
    """
    return VectorEnv(name, num_envs, seed=seed, role=role, **config)


def env_names():
    """Every registered environment."""
    return list(_masbatch.env_names())


def env_params(name):
    """An environment's keys: a list of {"name", "type", "default", "doc"}."""
    return list(_masbatch.env_params(name))
