"""Experiment grids: methods x seeds x conditions x objects, trained then evaluated.

A grid file (YAML)::

    name: priors
    methods: [graff, com, none]        # graff, graff-map, graff-contact, com, none, expert
    seeds: [0, 1, 2]
    conditions: [clean, noisy]         # evaluation conditions
    objects: [mug]                     # training objects (one policy over all of them)
    eval_objects: {seen: [mug], novel: [axe]}   # optional; default: seen = objects
    train: {preset: cpu, steps: 50000, obs: [proprio, distances]}
    eval: {episodes: 20}               # + affordance_checkpoint: Stage I model for novel objects
    robustness: {mass_ratios: [0.5, 1, 2], scale_ratios: [0.8, 1, 1.2], episodes: 5}  # optional

Each training run is a cell ``runs/<method>-s<seed>``; each evaluation chunk a cell
``evals/<method>-s<seed>-<condition>-<object>.json``. Finished cells are skipped, so an
interrupted grid resumes where it stopped; an interrupted training run resumes from its
checkpoint. Cells run in this process by default, or as Ray tasks on a cluster
(``address``; Ray is the optional extra ``graff[ray]``).
"""

from __future__ import annotations

import csv
import logging
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from graff.io import atomic_write, read_json, write_json
from graff.objects.registry import resolve_object

logger = logging.getLogger(__name__)

METHODS: dict[str, dict[str, str] | None] = {
    "graff": {"prior": "graff", "variant": "full"},
    "graff-map": {"prior": "graff", "variant": "map"},
    "graff-contact": {"prior": "graff", "variant": "contact"},
    "com": {"prior": "com", "variant": "full"},
    "none": {"prior": "none", "variant": "full"},
    "expert": None,  # the scripted expert: evaluated, not trained
}
CONDITIONS: dict[str, dict[str, Any]] = {
    "clean": {},
    "noisy": {"noise": "paper"},
    "tracking": {"noise": "tracking"},
}
GRID_KEYS = {
    "name",
    "methods",
    "seeds",
    "conditions",
    "objects",
    "eval_objects",
    "train",
    "eval",
    "robustness",
}
TRAIN_KEYS = {"preset", "steps", "obs", "n_envs"}
EVAL_KEYS = {"episodes", "functional_threshold", "force", "affordance_checkpoint"}
ROBUSTNESS_KEYS = {"mass_ratios", "scale_ratios", "episodes", "methods"}
TABLE_FIELDS = (
    "method",
    "seed",
    "condition",
    "split",
    "object",
    "success",
    "stability",
    "functionality",
    "final_affordance_distance",
    "episodes",
)


class GridError(ValueError):
    """A grid file is malformed."""


@dataclass(frozen=True)
class GridSpec:
    """A parsed, validated grid file."""

    name: str
    methods: tuple[str, ...]
    seeds: tuple[int, ...] = (0,)
    conditions: tuple[str, ...] = ("clean",)
    objects: tuple[str, ...] = ("mug",)
    eval_objects: dict[str, tuple[str, ...]] = field(default_factory=dict)
    train: dict[str, Any] = field(default_factory=dict)
    eval: dict[str, Any] = field(default_factory=dict)
    robustness: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_file(cls, path: str | Path) -> GridSpec:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: grid file not found")
        try:
            raw = yaml.safe_load(path.read_text())
        except yaml.YAMLError as err:
            raise GridError(f"{path}: invalid YAML ({err})") from err
        return cls.from_dict(raw, str(path))

    @classmethod
    def from_dict(cls, raw: Any, where: str = "grid") -> GridSpec:
        if not isinstance(raw, dict):
            raise GridError(f"{where}: expected a mapping of {sorted(GRID_KEYS)}")
        _check_keys(raw, GRID_KEYS, where)
        _check_keys(raw.get("train", {}), TRAIN_KEYS, f"{where}: train")
        _check_keys(raw.get("eval", {}), EVAL_KEYS, f"{where}: eval")
        _check_keys(raw.get("robustness") or {}, ROBUSTNESS_KEYS, f"{where}: robustness")
        methods = tuple(raw.get("methods", ()))
        unknown = [m for m in methods if m not in METHODS]
        if not methods or unknown:
            raise GridError(
                f"{where}: methods must be from {sorted(METHODS)}, got {unknown or '[]'}"
            )
        conditions = tuple(raw.get("conditions", ("clean",)))
        bad = [c for c in conditions if c not in CONDITIONS]
        if bad:
            raise GridError(f"{where}: unknown conditions {bad}; allowed: {sorted(CONDITIONS)}")
        objects = tuple(raw.get("objects", ("mug",)))
        eval_objects = {k: tuple(v) for k, v in (raw.get("eval_objects") or {}).items()}
        return cls(
            name=str(raw.get("name", "grid")),
            methods=methods,
            seeds=tuple(int(s) for s in raw.get("seeds", (0,))),
            conditions=conditions,
            objects=objects,
            eval_objects=eval_objects or {"seen": objects},
            train=dict(raw.get("train", {})),
            eval=dict(raw.get("eval", {})),
            robustness=dict(raw.get("robustness") or {}),
        )


def _check_keys(values: Any, allowed: set[str], where: str) -> None:
    if not isinstance(values, dict):
        raise GridError(f"{where}: expected a mapping")
    unknown = sorted(set(values) - allowed)
    if unknown:
        raise GridError(f"{where}: unknown keys {unknown}; allowed: {sorted(allowed)}")


# ---------------------------------------------------------------------- cells
def run_name(method: str, seed: int) -> str:
    return f"{method}-s{seed}"


def train_cell(spec_dict: dict[str, Any], method: str, seed: int, out: str) -> str:
    """Train (or resume, or skip) one method x seed; returns the run directory."""
    from graff.policy.config import DEFAULT_PRESET, TrainConfig
    from graff.policy.train import latest_checkpoint, resume, train

    spec = GridSpec(**spec_dict)
    run = Path(out) / "runs" / run_name(method, seed)
    if (run / "model.zip").is_file():
        return str(run)
    if (run / "config.json").is_file() and latest_checkpoint(run) is not None:
        resume(run, progress=False)
        return str(run)
    if run.exists():  # started but no checkpoint yet: start it again
        shutil.rmtree(run)
    method_options = METHODS[method]
    assert method_options is not None  # the expert is evaluated, never trained
    settings = spec.train
    overrides = {"ppo_total_steps": settings["steps"]} if "steps" in settings else {}
    if "n_envs" in settings:
        overrides["ppo_n_envs"] = settings["n_envs"]
    config = TrainConfig.from_preset(
        settings.get("preset", DEFAULT_PRESET),
        **method_options,
        objects=spec.objects,
        obs=settings.get("obs"),  # None: the preset's
        seed=seed,
        **overrides,
    )
    train(config, run, progress=False)
    return str(run)


def eval_cell(
    spec_dict: dict[str, Any], method: str, seed: int, condition: str, obj: str, out: str
) -> str:
    """Evaluate one trained run (or the expert) on one object and condition."""
    from graff.evaluation.protocol import EvalConfig, evaluate
    from graff.experiment.policies import policy_factory

    spec = GridSpec(**spec_dict)
    path = Path(out) / "evals" / f"{run_name(method, seed)}-{condition}-{obj}.json"
    if path.is_file():
        return str(path)
    source = (
        "expert" if METHODS[method] is None else str(Path(out) / "runs" / run_name(method, seed))
    )
    make_policy, options = policy_factory(source)
    options = {**{k: v for k, v in options.items() if k != "object"}, **CONDITIONS[condition]}
    settings = dict(spec.eval)
    checkpoint = settings.pop("affordance_checkpoint", None)
    novel = obj in spec.eval_objects.get("novel", ())
    if checkpoint and novel and options.get("prior") == "graff":
        # On novel objects the affordance points come from Stage I, not the ground truth.
        options.update(affordance_source="predicted", affordance_checkpoint=str(checkpoint))
    config = EvalConfig(seed=seed * 1000, **settings)
    result = evaluate(make_policy, [obj], options, config, progress=False)
    write_json(
        path,
        {
            "method": method,
            "seed": seed,
            "condition": condition,
            "object": obj,
            **{k: v for k, v in result.to_json().items() if k != "env_options"},
        },
    )
    return str(path)


def robustness_cell(spec_dict: dict[str, Any], method: str, out: str) -> str:
    """The mass x scale study of one method's seed-0 policy on the seen objects."""
    from graff.evaluation.protocol import EvalConfig, mass_scale_grid
    from graff.experiment.policies import policy_factory

    spec = GridSpec(**spec_dict)
    path = Path(out) / "robustness" / f"{method}.json"
    if path.is_file():
        return str(path)
    seed = spec.seeds[0]
    source = (
        "expert" if METHODS[method] is None else str(Path(out) / "runs" / run_name(method, seed))
    )
    make_policy, options = policy_factory(source)
    options = {k: v for k, v in options.items() if k != "object"}
    settings = spec.robustness
    config = EvalConfig(episodes=int(settings.get("episodes", 5)), seed=seed * 1000)
    objects = spec.eval_objects.get("seen", spec.objects)
    grid = mass_scale_grid(
        make_policy,
        objects,
        settings.get("mass_ratios", (0.5, 1.0, 2.0)),
        settings.get("scale_ratios", (0.8, 1.0, 1.2)),
        options,
        config,
        progress=False,
    )
    write_json(path, {"method": method, "seed": seed, "objects": list(objects), "grid": grid})
    return str(path)


# ---------------------------------------------------------------------- grids
def run_grid(spec: GridSpec, out: str | Path, address: str | None = None) -> Path:
    """Run every cell not yet done; collect ``results.csv``; returns its path."""
    out = Path(out)
    # Every object first: a misspelt one fails now, not after the training cells have run.
    every = (*spec.objects, *(o for objs in spec.eval_objects.values() for o in objs))
    for name in dict.fromkeys(every):
        resolve_object(name)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "grid.json", asdict(spec))
    spec_dict = asdict(spec)
    trained = [(m, s) for m in spec.methods for s in spec.seeds if METHODS[m] is not None]
    evals = [
        (m, s, c, o)
        for m in spec.methods
        for s in spec.seeds
        for c in spec.conditions
        for objs in spec.eval_objects.values()
        for o in objs
    ]
    _execute([(train_cell, (spec_dict, m, s, str(out))) for m, s in trained], "train", address)
    _execute([(eval_cell, (spec_dict, *cell, str(out))) for cell in evals], "evaluate", address)
    if spec.robustness:
        methods = spec.robustness.get("methods", spec.methods)
        cells = [(robustness_cell, (spec_dict, m, str(out))) for m in methods]
        _execute(cells, "robustness", address)
    return collect(spec, out)


def collect(spec: GridSpec, out: Path) -> Path:
    """Gather every evaluation cell into ``results.csv`` and ``results.json``."""
    rows = []
    for method in spec.methods:
        for seed in spec.seeds:
            for condition in spec.conditions:
                for split, objs in spec.eval_objects.items():
                    for obj in objs:
                        path = out / "evals" / f"{run_name(method, seed)}-{condition}-{obj}.json"
                        cell = read_json(path, "evaluation cell")
                        metrics = next(iter(cell["per_object"].values()))
                        rows.append(
                            {
                                "method": method,
                                "seed": seed,
                                "condition": condition,
                                "split": split,
                                "object": obj,
                                **{k: metrics[k] for k in TABLE_FIELDS[5:]},
                            }
                        )

    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=TABLE_FIELDS)
            writer.writeheader()
            writer.writerows(rows)

    atomic_write(out / "results.csv", write)
    write_json(out / "results.json", {"grid": asdict(spec), "rows": rows})
    return out / "results.csv"


def _execute(
    tasks: list[tuple[Callable[..., Any], tuple]], stage: str, address: str | None
) -> None:
    """Run cells here one by one, or as Ray tasks on the cluster at ``address``."""
    if address is None:
        from tqdm import tqdm

        for fn, args in tqdm(tasks, desc=stage, unit="cell"):
            fn(*args)
        return
    ray = _init_ray(address)
    logger.info("%s: %d Ray tasks", stage, len(tasks))
    remote = {fn: ray.remote(fn) for fn in {fn for fn, _ in tasks}}
    ray.get([remote[fn].remote(*args) for fn, args in tasks])


def _init_ray(address: str):
    try:
        import ray
    except ImportError as err:
        raise RuntimeError("--address needs Ray: pip install 'graff[ray]'") from err
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        ray.init(**kwargs) if address == "local" else ray.init(address=address, **kwargs)
    return ray
