"""``vlaprobe``: every workflow stage as a subcommand, so a rule's script and a person at a shell agree."""

from __future__ import annotations

import argparse
import json
import sys

from .config import ConfigError, load_config, rollout_params, tasks_of
from .runtime import start_job


def _cmd_tasks(args: argparse.Namespace) -> int:
    from .policies import expert_tasks
    from .sim import get_task, list_tasks

    for name in list_tasks(args.suite):
        spec = get_task(args.suite, name)
        mark = "expert" if name in expert_tasks() else "-"
        print(f"{name:50s} {mark:7s} {spec.n_init_states:3d} init states  {spec.instruction!r}")
    return 0


def _cmd_check_config(args: argparse.Namespace) -> int:
    from .config import config_warnings, describe_source, workflow_config

    cfg, source = workflow_config(args.config)
    print(f"config OK: suite {cfg['suite']}, tasks: {', '.join(tasks_of(cfg))}")
    print(f"effective config: {describe_source(source)}")
    for line in config_warnings(cfg):
        print(f"warning: {line}")
    return 0


def _cmd_rollout(args: argparse.Namespace) -> int:
    from .rollouts import RolloutJob, run_rollout_shard

    cfg = load_config(args.config)
    suite = args.suite or cfg["suite"]
    start_job(args.log)
    job = RolloutJob(**rollout_params(cfg, suite, args.task, args.block))
    summary = run_rollout_shard(job, args.out)
    print(json.dumps(summary))
    return 0


def _cmd_features(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .backbones import backbone_threads, make_backbone
    from .config import backbone_batch_size, backbone_entry
    from .features import run_feature_shard

    cfg = load_config(args.config)
    entry = backbone_entry(cfg, args.backbone)
    bb = make_backbone(entry)
    start_job(args.log)
    outs = {layer: str(Path(args.out_dir) / f"{layer}.parquet") for layer in bb.layers}
    summary = run_feature_shard(
        entry,
        args.rollout,
        outs,
        batch_size=backbone_batch_size(cfg, args.backbone),
        threads=args.threads or backbone_threads(bb),
    )
    print(json.dumps({**summary, "outputs": outs}))
    return 0


def _cmd_probe(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .config import PROBE_OUTPUTS, backbone_layers, probe_info, probe_settings, shard_paths
    from .probes import run_probe

    cfg = load_config(args.config)
    layers = backbone_layers(cfg)
    if args.backbone not in layers:
        raise ConfigError(
            f"--backbone {args.backbone!r}: no such backbone in the config; its backbones: "
            f"{', '.join(layers)}"
        )
    if args.layer not in layers[args.backbone]:
        raise ConfigError(
            f"--layer {args.layer!r}: backbone {args.backbone!r} writes no such layer; its layers: "
            f"{', '.join(layers[args.backbone])}"
        )
    start_job(args.log)
    out = Path(args.out_dir)
    outputs = {kind: str(out / f"{kind}.{ext}") for kind, ext in PROBE_OUTPUTS.items()}
    features = shard_paths(
        cfg, "feature_shard", args.results, stage="features", backbone=args.backbone, layer=args.layer
    )
    rollouts = shard_paths(cfg, "rollout_shard", args.results)
    missing = [p for p in [*features, *rollouts] if not Path(p).exists()]
    if missing:
        raise ConfigError(
            f"no shard at {missing[0]} ({len(missing)} of {len(features) + len(rollouts)} missing): "
            f"run the rollouts and features first (snakemake, or `vlaprobe rollout/features`)"
        )
    m = run_probe(
        features,
        rollouts,
        outputs,
        threads=args.threads,
        info=probe_info(cfg, args.backbone, args.layer),
        **probe_settings(cfg, args.target, args.split, args.seed),
    )
    print(json.dumps({k: m[k] for k in ("alpha", "r2", "spearman", "rmse", "mae", "n_train", "n_test")}))
    return 0


def _cmd_online(args: argparse.Namespace) -> int:
    from .config import family_entry, online_params
    from .online import OnlineJob, run_online_job

    cfg = load_config(args.config)
    start_job(args.log)
    settings = online_params(cfg, args.family, args.server, args.task, args.strategy)
    strategies = family_entry(cfg, args.family)["strategies"]
    if args.strategy not in strategies:
        raise ConfigError(
            f"--strategy {args.strategy!r} is not one of online family {args.family!r}'s strategies: "
            f"{', '.join(strategies)}"
        )
    if settings["probe"] is not None:
        if not args.probe:
            raise ValueError(f"strategy {args.strategy!r} scores candidates: pass --probe <probe.npz>")
        settings["probe"] = {**settings["probe"], "path": args.probe}
    elif args.probe:
        raise ConfigError(f"--probe: strategy {args.strategy!r} scores no candidate; it reads no probe")
    print(
        json.dumps(
            run_online_job(
                OnlineJob(**settings, threads=args.threads, branch_workers=args.branch_workers),
                args.out,
                _replans_path(args.out),
            )
        )
    )
    return 0


def _cmd_check_rollouts(args: argparse.Namespace) -> int:
    from .storage.contracts import ContractError, check_rollout_table, check_unique_episodes, rollout_identity

    again = sorted({p for p in args.paths if args.paths.count(p) > 1})
    if again:
        raise ConfigError(f"{again[0]} is given twice: its episodes would be counted twice")
    identities = {}
    for path in args.paths:
        table = check_rollout_table(path)  # its columns, invariants and the identity its path names
        if not table.num_rows:
            raise ContractError(f"{path}: empty rollout shard (0 frames)")
        identities[path] = rollout_identity(table, path)
        print(f"{path}: OK ({table.num_rows} frames)")
    check_unique_episodes(identities)
    return 0


def _cmd_export_lerobot(args: argparse.Namespace) -> int:
    from .config import shard_paths
    from .lerobot_dataset import export_lerobot

    shards = args.shards or shard_paths(load_config(args.config), "rollout_shard", args.results)
    start_job(args.log)
    print(json.dumps(export_lerobot(shards, args.out, repo_id=args.repo_id, overwrite=args.force)))
    return 0


def _cmd_import_lerobot(args: argparse.Namespace) -> int:
    from .config import result
    from .lerobot_dataset import import_lerobot

    start_job(args.log)
    written = import_lerobot(
        args.dataset,
        result("rollout_shard", args.results),
        suite=args.suite,
        success_key=args.success_key,
        gamma=args.gamma,
        policy=args.policy,
        overwrite=args.force,
    )
    for path in written:
        print(path)
    return 0


def _write_and_print(table, out: str) -> None:
    """A result table to ``out`` (Parquet if it ends in .parquet, else CSV with list cells as JSON), and all
    of its rows to stdout."""
    from pathlib import Path

    import polars as pl

    from .storage import parquet

    Path(out).parent.mkdir(parents=True, exist_ok=True)
    if out.endswith(".parquet"):
        parquet.write_frame(table, out)
    else:
        lists = [c for c, t in table.schema.items() if isinstance(t, pl.List)]
        table.with_columns(
            pl.col(c).map_elements(lambda v: json.dumps(list(v)), return_dtype=pl.String) for c in lists
        ).write_csv(out)
    with pl.Config(tbl_rows=200):
        print(table)


def _cmd_rescue(args: argparse.Namespace) -> int:
    from .config import policy_chunk_size, policy_options
    from .online.rescue import rescue_summary, rescue_table

    cfg = load_config(args.config)
    chunk = policy_chunk_size(cfg)
    if chunk is not None and args.h > chunk[0]:
        raise ConfigError(
            f"--h {args.h}: more actions per replan than the policy's chunk of {chunk[0]} ({chunk[1]})"
        )
    start_job(args.log)
    opts = policy_options(cfg, args.task)
    for key in ("temperature", "perception_temperature"):
        if getattr(args, key) is not None:
            opts[key] = getattr(args, key)
    points = list(args.points)
    table = rescue_table(
        cfg["suite"],
        args.task,
        n_init=args.n_init,
        K=args.K,
        h=args.h,
        points=points,
        seed=args.seed,
        max_steps=cfg["online"]["max_steps"],
        policy=cfg["policy"]["name"],
        **opts,
    )
    _write_and_print(table, args.out)
    print(rescue_summary(table))
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from .config import policy_options
    from .online.regime import calibrate

    cfg = load_config(args.config)
    for name, values in (("--task", args.task or []), ("--temperatures", args.temperatures)):
        if len(set(values)) != len(values):
            raise ConfigError(f"{name}: each once (a repeated one would be a duplicated row)")
    start_job(args.log)
    tasks = args.task or tasks_of(cfg)
    frames = [
        calibrate(
            cfg["suite"],
            [t],
            args.temperatures,
            n_init=args.n_init,
            seed=args.seed,
            max_steps=cfg["sim"]["max_steps"],
            policy=cfg["policy"]["name"],
            **{k: v for k, v in policy_options(cfg, t).items() if k != "temperature"},
        )
        for t in tasks
    ]
    import polars as pl

    _write_and_print(pl.concat(frames), args.out)
    return 0


def _cmd_regime(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .config import family_entry, family_task_policy
    from .online.regime import regime_lines, regime_summary, regime_table

    cfg = load_config(args.config)
    start_job(args.log)
    from .online.strategies import STRATEGIES, needs_probe

    fam = family_entry(cfg, args.family)
    servers = {seed: name for f in cfg["online"]["families"] for name, seed in f["servers"].items()}
    if args.seed in servers:
        raise ConfigError(
            f"--seed {args.seed}: a server seed of the config ({servers[args.seed]}): the screening "
            f"would run the units it screens for; keep it apart"
        )
    free = [name for name in STRATEGIES if not needs_probe(name)]
    bad = [name for name in args.strategies if name not in free]
    if bad or len(set(args.strategies)) != len(args.strategies):
        raise ConfigError(
            f"--strategies {' '.join(args.strategies)}: each once, among the strategies that need no "
            f"probe: {', '.join(free)}"
        )
    tasks = args.task or fam["tasks"]
    outside = [t for t in tasks if t not in fam["tasks"]]
    if outside:
        raise ConfigError(f"--task {outside[0]!r} is not a task of family {args.family!r}: {fam['tasks']}")
    options = {}
    for t in tasks:
        opts = family_task_policy(cfg, fam, t)
        options[t] = opts | ({"temperature": args.temperature} if args.temperature is not None else {})
    table = regime_table(
        cfg["suite"],
        options,
        units=args.units,
        seed=args.seed,
        K=fam["K"],
        h=fam["h"],
        strategies=args.strategies,
        max_steps=cfg["online"]["max_steps"],
        policy=cfg["policy"]["name"],
        jobs=args.jobs,
    )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    table.write_csv(args.out)
    summary = regime_summary(table)
    summary.write_csv(_summary_path(args.out))
    for line in regime_lines(summary):
        print(line)
    return 0


def _cmd_results_page(args: argparse.Namespace) -> int:
    from .reporting.summary import write_results_page

    print(write_results_page(args.results, args.out, title=args.title, sections=args.sections))
    return 0


def _cmd_config_docs(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .config.docs import config_reference

    text = config_reference()
    if args.out:
        Path(args.out).write_text(text)
    else:
        print(text, end="")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with the CLI's one-line errors (``vlaprobe: error: ...``, exit status 2) for bad arguments too."""

    def error(self, message: str):
        self.exit(2, f"vlaprobe: error: {self.prog}: {message} (--help for the arguments)\n")


def _bounded_int(low: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{value} is below {low}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


def _finite(low: float = float("-inf")):
    def parse(text: str) -> float:
        import math

        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(value) or value < low:
            raise argparse.ArgumentTypeError(f"{text} is not a finite number >= {low:g}")
        return value

    parse.__name__ = "number"
    return parse


def _branch_point(text: str) -> str | float:
    """A rescue branch point: 'phases' or a fraction of the failed episode in [0, 1]."""
    if text == "phases":
        return text
    value = _finite()(text)
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"{text} is neither 'phases' nor a fraction in [0, 1]")
    return value


def _discount(text: str) -> float:
    """A discount in (0, 1], as rollouts.gamma."""
    value = _finite()(text)
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"{text} is not a discount in (0, 1]")
    return value


COUNT, SEED, NONNEG = _bounded_int(1), _bounded_int(0), _finite(0.0)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="vlaprobe", description=__doc__)
    p.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("tasks", help="list the tasks of a LIBERO suite and which have a scripted expert")
    s.add_argument("--suite", default="libero_goal")
    s.set_defaults(func=_cmd_tasks)

    s = sub.add_parser("config-docs", help="the Markdown reference of every config key (config/README.md)")
    s.add_argument("--out", default=None, help="write it here instead of stdout")
    s.set_defaults(func=_cmd_config_docs)

    s = sub.add_parser(
        "results-page",
        help="the documentation's results page of a finished run (tables, figures, provenance)",
    )
    s.add_argument("--results", default="results", help="the finished run's results directory")
    s.add_argument("--out", required=True, help="the page's directory (index.md and its figures)")
    s.add_argument("--title", default="Results of the default run")
    s.add_argument(
        "--sections",
        nargs="+",
        metavar="TABLE",
        help="only these tables (and their figures), e.g. scorer_diagnostic; all by default",
    )
    s.set_defaults(func=_cmd_results_page)

    s = sub.add_parser("check-config", help="validate a config against the schema and LIBERO")
    s.add_argument(
        "--config",
        nargs="+",
        default=["config/config.yaml"],
        metavar="FILE",
        help="the config; several files are layered in their order, as `snakemake --configfile A B` does",
    )
    s.set_defaults(func=_cmd_check_config)

    s = sub.add_parser("rollout", help="run one rollout shard (suite, task, seed block) into a Parquet file")
    s.add_argument("--config", default="config/config.yaml")
    s.add_argument("--suite", default=None, help="default: the config's suite")
    s.add_argument("--task", required=True)
    s.add_argument("--block", type=SEED, required=True)
    s.add_argument("--out", required=True)
    s.add_argument("--log", default=None)
    s.set_defaults(func=_cmd_rollout)

    s = sub.add_parser("features", help="one configured backbone over one rollout shard (a shard per layer)")
    s.add_argument("--config", default="config/config.yaml")
    s.add_argument("--backbone", required=True, help="a name under the config's backbones")
    s.add_argument("--rollout", required=True, help="rollout shard (Parquet)")
    s.add_argument("--out-dir", required=True, help="writes <out-dir>/<layer>.parquet")
    s.add_argument("--threads", type=COUNT, default=None, help="default: the backbone's job threads")
    s.add_argument("--log", default=None)
    s.set_defaults(func=_cmd_features)

    s = sub.add_parser("probe", help="one seeded ridge probe of a backbone layer over a run's feature shards")
    s.add_argument("--config", default="config/config.yaml")
    s.add_argument("--results", default="results", help="the run's results directory")
    s.add_argument("--backbone", required=True)
    s.add_argument("--layer", required=True)
    s.add_argument("--target", default="value_mc")
    s.add_argument("--split", default="demo", choices=["demo", "task"])
    s.add_argument("--seed", type=SEED, default=0)
    s.add_argument("--threads", type=COUNT, default=1)
    s.add_argument("--out-dir", required=True, help="writes probe.npz, metrics.json, predictions.parquet")
    s.add_argument("--log", default=None)
    s.set_defaults(func=_cmd_probe)

    s = sub.add_parser("online", help="one online job (family, server, task, strategy) of the config")
    s.add_argument("--config", default="config/config.yaml")
    s.add_argument("--family", required=True)
    s.add_argument("--server", required=True)
    s.add_argument("--task", required=True)
    s.add_argument("--strategy", required=True)
    s.add_argument("--probe", default=None, help="probe.npz for value/probe_only")
    s.add_argument("--threads", type=COUNT, default=1)
    s.add_argument(
        "--branch-workers",
        type=COUNT,
        default=1,
        help="processes for a value replan's K simulator branches (results identical for any number)",
    )
    s.add_argument("--out", required=True, help="episodes Parquet (replans beside it)")
    s.add_argument("--log", default=None)
    s.set_defaults(func=_cmd_online)

    s = sub.add_parser("calibrate", help="success rate against temperature per task (greedy and sampled)")
    s.add_argument("--config", default="config/config.yaml")
    s.add_argument("--task", action="append", help="repeatable; default: the config's tasks")
    s.add_argument("--temperatures", type=NONNEG, nargs="+", default=[0.0, 0.5, 1.0, 1.5, 2.0])
    s.add_argument("--n-init", type=COUNT, default=10, help="initial states (episodes) per point")
    s.add_argument("--seed", type=SEED, default=0)
    s.add_argument("--out", required=True, help="CSV table")
    s.add_argument("--log", default=None)
    s.set_defaults(func=_cmd_calibrate)

    s = sub.add_parser("rescue", help="where greedy fails, how many of K sampled prefixes lead to success")
    s.add_argument("--config", default="config/config.yaml")
    s.add_argument("--task", required=True)
    s.add_argument(
        "--temperature", type=NONNEG, default=None, help="chunk temperature (default: the config's)"
    )
    s.add_argument(
        "--perception-temperature",
        type=NONNEG,
        default=None,
        help="perception-error scale (default: the config's, else the temperature)",
    )
    s.add_argument("--K", type=COUNT, default=16)
    s.add_argument("--h", type=COUNT, default=5)
    s.add_argument(
        "--points",
        nargs="+",
        type=_branch_point,
        default=["phases", 0.25, 0.5, 0.75],
        help="where to branch: 'phases' (every replan entering a recipe phase) and/or fractions of "
        "the failed greedy episode",
    )
    s.add_argument("--n-init", type=COUNT, default=10)
    s.add_argument("--seed", type=SEED, default=0)
    s.add_argument("--out", required=True, help="CSV table")
    s.add_argument("--log", default=None)
    s.set_defaults(func=_cmd_rescue)

    s = sub.add_parser(
        "regime",
        help="paired greedy vs random of an online family, physics only: rates, Wilson "
        "intervals, paired bootstrap CI and McNemar p",
    )
    s.add_argument("--config", default="config/config.yaml")
    s.add_argument("--family", required=True)
    s.add_argument("--task", action="append", help="repeatable; default: the family's tasks")
    s.add_argument("--units", type=COUNT, default=50, help="paired units (episodes per strategy) per task")
    s.add_argument(
        "--strategies", nargs="+", default=["greedy", "random"], help="strategies that need no probe"
    )
    s.add_argument("--temperature", type=NONNEG, default=None, help="override the family's temperature")
    s.add_argument(
        "--seed", type=SEED, default=0, help="screening seed (keep it apart from the server seeds)"
    )
    s.add_argument("--jobs", type=COUNT, default=1, help="worker processes")
    s.add_argument("--out", required=True, help="per-unit CSV; the summary goes to <out>_summary.csv")
    s.add_argument("--log", default=None)
    s.set_defaults(func=_cmd_regime)

    s = sub.add_parser("check-rollouts", help="check rollout shards against the frame-table contract")
    s.add_argument("paths", nargs="+")
    s.set_defaults(func=_cmd_check_rollouts)

    s = sub.add_parser("export-lerobot", help="rollout shards as one LeRobot dataset (the `vla` environment)")
    s.add_argument(
        "shards", nargs="*", help="rollout shards (default: every shard of --config under --results)"
    )
    s.add_argument("--config", default="config/config.yaml")
    s.add_argument("--results", default="results")
    s.add_argument(
        "--out", required=True, help="the dataset's root directory (--force replaces a dataset there)"
    )
    s.add_argument("--repo-id", default="vlaprobe/rollouts", help="the dataset's name in its metadata")
    s.add_argument("--log", default=None)
    s.set_defaults(func=_cmd_export_lerobot)

    s = sub.add_parser(
        "import-lerobot",
        help="a LeRobot dataset with an outcome label as rollout shards under "
        "--results, where the offline stages read them",
    )
    s.add_argument("dataset", help="the dataset's root directory")
    s.add_argument("--results", default="results")
    s.add_argument("--suite", default=None, help="its LIBERO suite (needed unless vlaprobe exported it)")
    s.add_argument(
        "--success-key", default="success", help="the per-frame outcome feature (e.g. next.success)"
    )
    s.add_argument(
        "--gamma",
        type=_discount,
        default=None,
        help="discount of value_mc (default 0.99; an exported dataset keeps its shards' own)",
    )
    s.add_argument(
        "--policy", default=None, help="the policy column (default: lerobot:<dataset folder name>)"
    )
    s.add_argument("--force", action="store_true", help="replace rollout shards that already exist")
    s.add_argument("--log", default=None)
    s.set_defaults(func=_cmd_import_lerobot)
    for name in WRITES_RESULTS:
        sub.choices[name].add_argument(
            "--force", action="store_true", help="replace outputs that already exist"
        )
    return p


# Commands whose outputs are results: they refuse to replace existing ones unless --force.
WRITES_RESULTS = ("rollout", "features", "probe", "online", "calibrate", "rescue", "regime", "export-lerobot")


def _replans_path(out: str) -> str:
    """The per-replan table beside an online command's episode table: ``x.parquet`` -> ``x.replans.parquet`` in
    the same directory (only the file name's suffix is replaced)."""
    from pathlib import Path

    path = Path(out)
    stem = path.name[: -len(".parquet")] if path.name.endswith(".parquet") else path.name
    return str(path.with_name(f"{stem}.replans.parquet"))


def _summary_path(out: str) -> str:
    """The regime command's summary beside its per-unit table."""
    from pathlib import Path

    return str(Path(out).with_suffix("")) + "_summary.csv"


# Output suffixes of commands whose --out is one file of a known format.
OUT_SUFFIXES = {
    "rollout": (".parquet",),
    "online": (".parquet",),
    "calibrate": (".csv", ".parquet"),
    "rescue": (".csv", ".parquet"),
    "regime": (".csv",),
}


def _check_output_paths(args: argparse.Namespace) -> None:
    """Output paths that cannot be written are refused before any work: an --out that is a directory or has a
    file for a parent, an --out-dir that is a file, an --out of another format than the command writes, and a
    rollout --out at a DAG path naming another shard than the one it writes."""
    from pathlib import Path

    out, out_dir = getattr(args, "out", None), getattr(args, "out_dir", None)
    if out_dir is not None and Path(out_dir).exists() and not Path(out_dir).is_dir():
        raise ConfigError(f"--out-dir {out_dir}: a file, not a directory")
    if out is None or args.command in ("export-lerobot", "results-page"):  # their --out is a directory
        if out is not None and Path(out).exists() and not Path(out).is_dir():
            raise ConfigError(f"--out {out}: a file, not a directory")
        return
    path = Path(out)
    if path.is_dir():
        raise ConfigError(f"--out {out}: a directory; give the file to write")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"--out {out}: {parent} is a file, not a directory")
            break
    suffixes = OUT_SUFFIXES.get(args.command)
    if suffixes and path.suffix not in suffixes:
        raise ConfigError(f"--out {out}: {args.command} writes {' or '.join(suffixes)}")
    if args.command in ("rollout", "online"):
        from .storage.layout import parse_result

        if args.command == "rollout":
            claimed = parse_result("rollout_shard", out)
            asked = {"task": args.task, "block": args.block, **({"suite": args.suite} if args.suite else {})}
        else:
            claimed = parse_result("online_episodes", out)
            asked = {k: getattr(args, k) for k in ("family", "server", "task", "strategy")}
        wrong = {k: v for k, v in (claimed or {}).items() if k in asked and asked[k] != v}
        if wrong:
            key = next(iter(wrong))
            raise ConfigError(
                f"--out {out}: the DAG path of {key} {wrong[key]!r}, but this job's is {key} "
                f"{asked[key]!r}: readers would refuse it"
            )


def _existing_outputs(args: argparse.Namespace) -> list[str]:
    """The files this command would replace."""
    from pathlib import Path

    if args.command not in WRITES_RESULTS or args.force:
        return []
    paths = [Path(args.out)] if getattr(args, "out", None) else []
    if args.command == "online":
        paths.append(Path(_replans_path(args.out)))
    if args.command == "regime":
        paths.append(Path(_summary_path(args.out)))
    if args.command == "features":
        paths += sorted(Path(args.out_dir).glob("*.parquet"))
    if args.command == "probe":
        from .config import PROBE_OUTPUTS

        paths += [Path(args.out_dir) / f"{kind}.{ext}" for kind, ext in PROBE_OUTPUTS.items()]
    return [str(p) for p in paths if p.exists()]


def main(argv: list[str] | None = None) -> int:
    """Run one command; an error is one line on stderr and exit status 2 (``--debug``: the traceback)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # a bad argument (its one line is printed) or --help
        return int(exc.code or 0)
    try:
        _check_output_paths(args)
        existing = _existing_outputs(args)
        if existing:
            raise ConfigError(
                f"{existing[0]} exists ({len(existing)} output(s) would be replaced); pass --force "
                f"to replace them"
            )
        return args.func(args)
    except (ConfigError, KeyError, ValueError, RuntimeError, OSError, ImportError, MemoryError) as exc:
        if args.debug:
            raise
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        lines = [line.strip() for line in str(msg).splitlines() if line.strip()]
        print(f"vlaprobe: error: {' '.join(lines)}", file=sys.stderr)  # one line, every problem in it
        return 2


if __name__ == "__main__":
    sys.exit(main())
