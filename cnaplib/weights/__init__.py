"""Pretrained value-iteration executors shipped with the library, and how each was made.

Each executor is a state dict ``NAME.pt`` beside a ``NAME.json`` that records the command, seed,
library version, training time and the accuracy it reached on fresh graphs. ``python -m cnaplib
train-executor NAME`` remakes one; :func:`load_pretrained` loads one (``weights_only=True``),
after checking its bytes against the ``sha256`` its JSON records.
"""

from __future__ import annotations

import hashlib
import io
import platform
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from .. import __version__
from ..executor import ExecutorConfig, ValueIterationExecutor, evaluate_executor, train_executor
from ..io import atomic_write_bytes, atomic_write_json, read_json
from ..mdp import TabularMDP, binary_tree_mdps, random_mdps

WEIGHTS_DIR = Path(__file__).resolve().parent


@dataclass(frozen=True)
class PretrainedSpec:
    """What a pretrained executor is trained on."""

    family: str
    """graph family of the training MDPs, or 'binary-tree'"""
    n_states: int | None
    """states per training MDP (None for binary trees, whose size varies)"""
    n_actions: int
    """actions per training MDP"""
    purpose: str
    """where the course uses it"""
    n_graphs: int = 500
    """training MDPs (section 4.1 and 4.2: 500)"""
    seed: int = 0
    """seed of the training graphs and of the network's initialisation"""
    structure: str = "shared"
    """edge structure of the random MDPs, see cnaplib.mdp.random_mdp"""
    validate_on: tuple[str, ...] = ()
    """families of fresh graphs of the same size the accuracy is recorded on"""
    config: ExecutorConfig = field(default_factory=ExecutorConfig)

    def mdps(self, n: int, seed) -> list[TabularMDP]:
        if self.family == "binary-tree":
            return binary_tree_mdps(n, seed=seed)
        return random_mdps(self.family, n, self.n_states, self.n_actions, seed=seed, structure=self.structure)

    def training_mdps(self) -> list[TabularMDP]:
        return self.mdps(self.n_graphs, seed=self.seed)

    def validation_mdps(self, family: str, n: int = 40) -> list[TabularMDP]:
        # A seed sequence of its own: never the training graphs.
        seed = [self.seed, 1]
        if family == "binary-tree":
            return binary_tree_mdps(n, seed=seed)
        return random_mdps(family, n, self.n_states, self.n_actions, seed=seed, structure=self.structure)


PRETRAINED: dict[str, PretrainedSpec] = {
    "erdos-renyi-20x5": PretrainedSpec(
        "erdos-renyi", 20, 5, "Tables 4.1.1-4.1.3", validate_on=("erdos-renyi", "barabasi-albert")
    ),
    "erdos-renyi-20x8": PretrainedSpec(
        "erdos-renyi", 20, 8, "XLVIN-R / CNAP-R (section 4.2)", validate_on=("erdos-renyi", "barabasi-albert")
    ),
    "binary-tree": PretrainedSpec("binary-tree", None, 2, "XLVIN-B / CNAP-B (section 4.2)", validate_on=("binary-tree",)),
    # The original MuJoCo code's executor: width 64 like its encoder and transition, layer
    # normalisation, max aggregation (section 4.4, appendix A.5).
    "erdos-renyi-mujoco": PretrainedSpec(
        "erdos-renyi", 20, 8, "CNAP-R on MuJoCo (section 4.4)", validate_on=("erdos-renyi", "barabasi-albert"),
        config=ExecutorConfig(hidden_dim=64, aggregation="max", layernorm=True),
    ),
}


def _check_name(name: str) -> PretrainedSpec:
    if name not in PRETRAINED:
        raise ValueError(f"name must be one of {list(PRETRAINED)}, got {name!r}")
    return PRETRAINED[name]


def binned_means(values: list[float], n_bins: int) -> list[float]:
    """The mean of each of ``n_bins`` consecutive chunks: a training curve small enough for JSON."""
    chunks = np.array_split(np.asarray(values, dtype=np.float64), min(n_bins, len(values)))
    return [float(c.mean()) for c in chunks]


def validate(executor: ValueIterationExecutor, spec: PretrainedSpec) -> dict:
    """Accuracy and MSE of ``executor`` on 40 fresh graphs of each family in ``spec.validate_on``."""
    out = {}
    for family in spec.validate_on:
        scores = evaluate_executor(executor, spec.validation_mdps(family))
        out[family] = {
            "accuracy_mean": float(scores.accuracy.mean()),
            "accuracy_std": float(scores.accuracy.std()),
            "mse_mean": float(scores.mse.mean()),
            "mse_std": float(scores.mse.std()),
            "n_graphs": int(len(scores.accuracy)),
        }
    return out


def train_pretrained(name: str, out_dir: str | Path = WEIGHTS_DIR, *, progress: bool = True) -> dict:
    """Train the executor ``name`` from its spec and write ``NAME.pt`` and ``NAME.json`` atomically."""
    spec = _check_name(name)
    executor, history = train_executor(spec.training_mdps(), spec.config, seed=spec.seed, progress=progress)
    buf = io.BytesIO()
    torch.save(executor.state_dict(), buf)
    data = buf.getvalue()
    spec_dict = asdict(spec)
    info = {
        "name": name,
        "command": f"python -m cnaplib train-executor {name}",
        "library_version": __version__,
        "torch_version": torch.__version__,
        "python_version": sys.version.split()[0],
        "platform": platform.platform(),
        "seed": spec.seed,
        "spec": spec_dict,
        "training_seconds": round(history.seconds, 2),
        "n_updates": len(history.losses),
        "final_loss": float(np.mean(history.losses[-100:])),
        "loss_curve": binned_means(history.losses, 100),
        "validation": validate(executor, spec),
        "sha256": hashlib.sha256(data).hexdigest(),
    }
    out_dir = Path(out_dir)
    atomic_write_bytes(out_dir / f"{name}.pt", data)
    atomic_write_json(out_dir / f"{name}.json", info)
    return info


def pretrained_info(name: str, weights_dir: str | Path = WEIGHTS_DIR) -> dict:
    """The JSON record of how the shipped executor ``name`` was made."""
    _check_name(name)
    path = Path(weights_dir) / f"{name}.json"
    if not path.exists():
        raise FileNotFoundError(f"no pretrained executor {name!r} at {path}; make it with: python -m cnaplib train-executor {name}")
    return read_json(path)


def _restore_hint(name: str, path: Path) -> str:
    return (
        f"restore it from git (git checkout -- {path}) or remake it with: python -m cnaplib "
        f"train-executor {name}"
    )


def load_pretrained(name: str, weights_dir: str | Path = WEIGHTS_DIR) -> ValueIterationExecutor:
    """The shipped executor ``name`` (one of ``PRETRAINED``), in eval mode.

    Where ``NAME.json`` records a ``sha256``, the bytes of ``NAME.pt`` must have it (checked on
    every load); a file that differs, or that is no state dict of this executor, is a ValueError
    that names the file and how to restore it.
    """
    spec = _check_name(name)
    path = Path(weights_dir) / f"{name}.pt"
    if not path.exists():
        raise FileNotFoundError(f"no pretrained executor {name!r} at {path}; make it with: python -m cnaplib train-executor {name}")
    data = path.read_bytes()
    info_path = Path(weights_dir) / f"{name}.json"
    recorded = read_json(info_path).get("sha256") if info_path.exists() else None
    if recorded is not None:
        actual = hashlib.sha256(data).hexdigest()
        if actual != recorded:
            raise ValueError(
                f"weights file {path} has sha256 {actual}, but {info_path} records sha256 {recorded}: "
                f"the file is corrupt or was changed; {_restore_hint(name, path)}"
            )
    executor = ValueIterationExecutor(spec.config)
    try:
        executor.load_state_dict(torch.load(io.BytesIO(data), weights_only=True))
    except Exception as e:
        first_line = (str(e).strip().splitlines() or [""])[0]  # torch's own advice (weights_only=False) is left out
        reason = type(e).__name__ + (f": {first_line}" if first_line and len(first_line) <= 100 else "")
        raise ValueError(
            f"weights file {path} is corrupt: it is not a state dict of the {name!r} executor "
            f"({reason}); {_restore_hint(name, path)}"
        ) from e
    return executor.eval()


def load_or_train(name: str, weights_dir: str | Path = WEIGHTS_DIR, *, progress: bool = True) -> ValueIterationExecutor:
    """Load ``name`` if it is present, else train it (and save it) first: the notebooks' pattern."""
    _check_name(name)
    if not (Path(weights_dir) / f"{name}.pt").exists():
        train_pretrained(name, weights_dir, progress=progress)
    return load_pretrained(name, weights_dir)
