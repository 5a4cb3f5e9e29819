"""The `mas` trainer from Python: train a run, continue one, load its policy."""

import json
import math
import os

import numpy as np

from . import _masbatch


def _toml_value(key, value):
    """A Python value as the TOML text `mas train --set key=value` takes."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(value, str):
        # A TOML basic string: JSON's escapes are TOML's, but TOML wants characters beyond
        # the BMP as themselves (not surrogate pairs) and DEL escaped.
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(key, v) for v in value) + "]"
    raise TypeError(f"overrides[{key!r}]: expected a bool, int, float, str or list, got {type(value).__name__}")


def _finish(end, run_dir):
    if end == "stopped":
        signal = _masbatch.stop_signal_name(_masbatch.last_stop_signal())
        raise KeyboardInterrupt(
            f"{run_dir}: stopped by {signal}; checkpoint written. Continue with "
            f"masbatch.resume({str(run_dir)!r}) or: mas train --resume {run_dir}"
        )
    with open(os.path.join(run_dir, "summary.json"), encoding="utf-8") as f:
        return json.load(f)


def train(config_path, out, overrides=None, quiet=False):
    """Trains a new run, as ``mas train --config CONFIG --set KEY=VALUE... --out OUT``.

    overrides: {"section.key": value}, e.g. {"run.total_steps": 20000, "sac.algo": "mas"}.
    Returns the run's summary.json as a dict. Bad input raises ValueError naming the key or
    value (and creates no run folder), failed I/O RuntimeError. Ctrl-C or SIGTERM stops the
    run at its next step with a checkpoint and raises KeyboardInterrupt; resume(out)
    continues it bitwise as if it had not stopped.
    """
    sets = [f"{k}={_toml_value(k, v)}" for k, v in (overrides or {}).items()]
    end = _masbatch.train(os.fspath(config_path), sets, os.fspath(out), "", bool(quiet))
    return _finish(end, out)


def resume(run_dir, quiet=False):
    """Continues a stopped run (``mas train --resume RUN``); returns its summary.json."""
    end = _masbatch.train("", [], "", os.fspath(run_dir), bool(quiet))
    return _finish(end, run_dir)


class Policy:
    """A trained run's deterministic policy tanh(mean(s; alpha)), loaded from its checkpoint.

    policy(obs, alpha) -> actions: obs (n, obs_dim) or (obs_dim,) float32; alpha a number or
    an (n,) array (MAS runs: the member of the family to act as; SACV0 / SACV1 runs act at
    their own alpha, policy.alpha, and take alpha=None); actions (n, act_dim) or (act_dim,)
    float32 in [-1, 1], a new array.
    """

    def __init__(self, run_dir):
        self._core = _masbatch.Policy(os.fspath(run_dir))
        self.run_dir = run_dir
        self.env = self._core.env
        self.algo = self._core.algo
        self.obs_dim = self._core.obs_dim
        self.act_dim = self._core.act_dim
        self.alpha_conditioned = self._core.alpha_conditioned

    @property
    def alpha(self):
        """SACV0 / SACV1: the alpha the policy acts at; MAS: its distribution's mean."""
        return self._core.alpha

    def __call__(self, obs, alpha=None):
        if alpha is None:
            if self.alpha_conditioned:
                raise ValueError(
                    f"{self.run_dir} is a MAS run, a family of policies: pass the alpha to act at"
                )
            alpha = self._core.alpha
        if np.ndim(alpha) == 0:
            alpha = float(alpha)  # numpy scalars and 0-d arrays alike
        obs = np.asarray(obs)
        single = obs.ndim == 1
        actions = self._core(obs[None, :] if single else obs, alpha)
        return actions[0] if single else actions

    def __repr__(self):
        return f"masbatch.Policy({self.algo} on {self.env}, from {self.run_dir!r})"


def load_policy(run_dir):
    """The policy of a run folder's checkpoint (see Policy)."""
    return Policy(run_dir)
