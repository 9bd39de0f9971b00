"""Workflow conventions: every rule logs, benchmarks, declares threads and resources and names an environment
file, and the environment files mirror pyproject's dependencies and extras."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib

import pytest
import yaml

from vlaprobe.config import conda_env

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run

RULE = re.compile(r"^(\s*)rule(?: (\w+))?:\s*$")


def rule_blocks(text: str) -> list[tuple[str, str]]:
    """(name, body) of every rule in a snakefmt-formatted file; loop-built rules are named by their
    ``name:`` directive."""
    lines, out = text.splitlines(), []
    starts = [(i, m) for i, line in enumerate(lines) if (m := RULE.match(line))]
    for k, (i, m) in enumerate(starts):
        end = starts[k + 1][0] if k + 1 < len(starts) else len(lines)
        body = "\n".join(lines[i + 1 : end])
        name = m.group(2) or re.search(r"name:\s*\n\s*(.+)", body).group(1).strip()
        out.append((name, body))
    return out


def test_every_rule_logs_benchmarks_and_declares_its_resources(root):
    rules = [
        r for p in sorted((root / "workflow" / "rules").glob("*.smk")) for r in rule_blocks(p.read_text())
    ]
    assert len(rules) >= 12
    envs, names = set(), set()
    for name, body in rules:
        for directive in ("log:", "benchmark:", "threads:", "resources:", "conda:"):
            assert f"\n    {directive}" in f"\n{body}" or f"\n        {directive}" in f"\n{body}", (
                name,
                directive,
            )
        res = body.split("resources:", 1)[1]
        assert "mem_mb=" in res and "runtime=" in res, name
        named = set(re.findall(r'conda:\s*\n\s*"([^"]+)"', body))
        # Only the LeRobot dataset export needs the vla environment whatever the config: LeRobot's dataset API.
        assert named <= (
            {"../../envs/vla.yaml"} if name == "lerobot_dataset" else {"../../envs/base.yaml"}
        ), name
        envs |= named
        names |= set(re.findall(r"conda:\s*\n\s*([A-Z_]+)", body))
    assert envs == {"../../envs/base.yaml", "../../envs/vla.yaml"}
    # Rules that may run a VLA take their environment from config.conda_env (base or vla) via common.smk.
    assert names == {"POLICY_ENV", "ONLINE_ENV"} | {"BACKBONE_ENVS"}, names
    envs |= {conda_env("scripted_expert"), conda_env("pi05")}
    for env in envs:
        assert (root / "workflow" / "rules" / env).resolve().is_file()


def _pip_list(env: dict) -> list[str]:
    pip = [d for d in env["dependencies"] if isinstance(d, dict)][0]["pip"]
    return [p for p in pip if not p.startswith("-e ")]


def _python(env: dict) -> str:
    return [d for d in env["dependencies"] if isinstance(d, str) and d.startswith("python")][0]


def test_environment_files_mirror_pyproject(root):
    project = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    base = yaml.safe_load((root / "envs" / "base.yaml").read_text())
    vla = yaml.safe_load((root / "envs" / "vla.yaml").read_text())
    assert _pip_list(base) == project["dependencies"]
    assert _pip_list(vla) == project["dependencies"] + project["optional-dependencies"]["vla"]
    assert _python(base) == "python" + project["requires-python"]
    # LeRobot 0.6.1 supports Python >=3.12 only.
    assert _python(vla) == "python>=3.12"
    for env in (base, vla):
        assert "-e ../" in [d for d in env["dependencies"] if isinstance(d, dict)][0]["pip"]


def test_profiles_leave_machine_settings_to_the_run(root):
    """The workflow profile applies to every run and overrides --profile per key: it must not pin cores,
    resource caps or default resources that would override the cluster profile."""
    default = yaml.safe_load((root / "profiles" / "default" / "config.yaml").read_text())
    assert not {"cores", "resources", "default-resources", "latency-wait", "jobs"} & set(default)
    slurm = yaml.safe_load((root / "profiles" / "slurm" / "config.yaml").read_text())
    assert slurm["executor"] == "slurm"
    groups = {g.split("=")[0] for g in slurm["group-components"]}
    smk_text = "\n".join(p.read_text() for p in (root / "workflow" / "rules").glob("*.smk"))
    declared = set(re.findall(r'group:\s*\n\s*"([^"]+)"', smk_text))
    assert (
        groups
        == declared
        == {
            "features_{suite}_{task}_{block}",
            "online_{family}_{server}",
            "probes_{backbone}_{layer}_{target}_{split}",
            "diagnostic_{family}",
            "rescue_{family}",
            "screening_{family}",
        }
    )


# The package's layer order, bottom first: a module may import only its own layer or the ones below it.
LAYERS = [
    {"vlaprobe", "storage", "runtime", "seeds", "targets", "hub", "stats", "encoders"},
    {"sim"},
    {"vla"},
    {"learned"},
    {"policies"},
    {"episodes"},
    {"rollouts"},
    {"lerobot_dataset"},
    {"preflight"},
    {"backbones"},
    {"features"},
    {"probes"},
    {"controls"},
    {"online"},
    {"reporting"},
    {"config"},
    {"cli"},
]


def _imports(root):
    """(module, imported vlaprobe module) for every import statement in src/vlaprobe, at any depth."""
    import ast

    pkg_root = root / "src"
    for path in sorted((pkg_root / "vlaprobe").rglob("*.py")):
        parts = list(path.relative_to(pkg_root).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        mod = parts[:-1] if is_pkg else parts
        here = mod if is_pkg else mod[:-1]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = (here[: len(here) - node.level + 1] if node.level else []) + (node.module or "").split(
                    "."
                )
                base = [b for b in base if b]
                targets = [base + [a.name] for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name.split(".") for a in node.names]
            else:
                continue
            for t in targets:
                if t and t[0] == "vlaprobe":
                    yield ".".join(mod), ".".join(t)


def _layer(module: str) -> int:
    parts = module.split(".")
    name = parts[1] if len(parts) > 1 else "vlaprobe"
    for i, layer in enumerate(LAYERS):
        if name in layer:
            return i
    if len(parts) > 2 or name[:1].isupper() or name.startswith("__"):  # an attribute of the package itself
        return 0
    raise AssertionError(
        f"module vlaprobe.{name} has no place in the layer order of tests/test_conventions.py"
    )


def test_imports_only_point_down_the_layer_order(root):
    """Every import in src/vlaprobe points to its own layer or one below (storage, runtime, seeds, targets,
    hub, stats, encoders -> sim -> vla -> learned -> policies -> episodes -> rollouts -> lerobot_dataset ->
    preflight -> backbones -> features -> probes -> controls -> online -> reporting -> config -> cli),
    function-level imports included; within a subpackage the modules form no cycle."""
    known = {m.split(".")[1] for m, _ in _imports(root) if "." in m}
    assert known <= set().union(*LAYERS), known - set().union(*LAYERS)
    up = [(m, t) for m, t in _imports(root) if _layer(t) > _layer(m)]
    assert not up, f"imports against the layer order: {up}"
    src = root / "src"
    modules = {
        ".".join(p.relative_to(src).with_suffix("").parts).removesuffix(".__init__")
        for p in (src / "vlaprobe").rglob("*.py")
    }

    def module_of(
        target: str,
    ) -> str:  # the longest prefix that is a module (a package's attribute: the package)
        parts = target.split(".")
        return next(".".join(parts[:k]) for k in range(len(parts), 0, -1) if ".".join(parts[:k]) in modules)

    graph: dict[str, set[str]] = {}
    for m, t in _imports(root):
        dst = module_of(t)
        if m.split(".")[:2] == dst.split(".")[:2] and dst != m and len(m.split(".")) > 1:
            graph.setdefault(m, set()).add(dst)

    def cycle_from(node, path):
        for nxt in graph.get(node, ()):
            if nxt in path:
                return path[path.index(nxt) :] + [nxt]
            found = cycle_from(nxt, path + [nxt])
            if found:
                return found
        return None

    for start in graph:
        assert not cycle_from(start, [start]), f"import cycle: {' -> '.join(cycle_from(start, [start]))}"


def test_config_reference_and_schema_enums_match_their_sources(root):
    """config/README.md is the schema's reference as `vlaprobe config-docs` writes it (regenerate it when the
    schema changes), and every enum of the schema equals the registry that the code checks against."""
    from vlaprobe.config import load_schema
    from vlaprobe.config.docs import config_reference
    from vlaprobe.online.strategies import STRATEGIES
    from vlaprobe.probes.ridge import DEFAULT_ALPHAS
    from vlaprobe.probes.splits import SPLITS
    from vlaprobe.rollouts import ROLLOUT_MODES
    from vlaprobe.sim.render import BACKENDS, RENDER_QUALITIES
    from vlaprobe.targets import TARGETS

    assert (root / "config" / "README.md").read_text() == config_reference(), (
        "run `vlaprobe config-docs --out config/README.md`"
    )
    props = load_schema()["properties"]
    assert props["sim"]["properties"]["render_backend"]["enum"] == list(BACKENDS)
    assert props["sim"]["properties"]["render_quality"]["enum"] == list(RENDER_QUALITIES)
    assert props["rollouts"]["properties"]["mode"]["enum"] == list(ROLLOUT_MODES)
    probes = props["probes"]["properties"]
    assert probes["targets"]["items"]["enum"] == list(TARGETS)
    assert probes["splits"]["items"]["enum"] == list(SPLITS)
    assert probes["alphas"]["default"] == list(DEFAULT_ALPHAS)
    fam = props["online"]["properties"]["families"]["items"]["properties"]
    assert fam["strategies"]["items"]["enum"] == list(STRATEGIES)
    assert (root / ".snakemake-workflow-catalog.yml").exists()


def test_the_code_is_formatted_and_linted(root):
    """ruff (pyproject.toml: line length 110, isort) over the package, the tests, the scripts and benchmarks."""
    ruff = [sys.executable, "-m", "ruff"]
    check = subprocess.run([*ruff, "check", "."], capture_output=True, text=True, cwd=root)
    assert check.returncode == 0, check.stdout[-3000:]
    fmt = subprocess.run([*ruff, "format", "--check", "."], capture_output=True, text=True, cwd=root)
    assert fmt.returncode == 0, fmt.stdout[-3000:]


def test_modules_have_substance_and_no_path_tricks(root):
    """No top-level module of the package under 40 lines (the package's __init__ is the package, not a
    module); nothing outside tests/ imports from tests/, and nothing edits sys.path to find code."""
    small = [
        p.name
        for p in (root / "src" / "vlaprobe").glob("*.py")
        if p.name != "__init__.py" and len(p.read_text().splitlines()) < 40
    ]
    assert not small, small
    helpers = {p.stem for p in (root / "tests").rglob("*.py")}
    for base in ("src", "benchmarks", "tools", "workflow"):
        for path in (root / base).rglob("*.py"):
            text = path.read_text()
            assert "sys.path.insert" not in text and "sys.path.append" not in text, path
            imported = set(re.findall(r"^\s*(?:from|import) (\w+)", text, re.M))
            assert not imported & (helpers | {"tests"}), (path, imported & helpers)
