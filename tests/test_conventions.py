"""Workflow conventions: every rule logs, benchmarks, declares threads and resources and names an environment
file, and the environment files mirror pyproject's dependencies and extras."""

from __future__ import annotations

import re
import tomllib

import yaml

from vlaprobe.config import conda_env

RULE = re.compile(r"^(\s*)rule(?: (\w+))?:\s*$")


def rule_blocks(text: str) -> list[tuple[str, str]]:
    """(name, body) of every rule in a snakefmt-formatted file; loop-built rules are named by their
    ``name:`` directive."""
    lines, out = text.splitlines(), []
    starts = [(i, m) for i, line in enumerate(lines) if (m := RULE.match(line))]
    for k, (i, m) in enumerate(starts):
        end = starts[k + 1][0] if k + 1 < len(starts) else len(lines)
        body = "\n".join(lines[i + 1:end])
        name = m.group(2) or re.search(r"name:\s*\n\s*(.+)", body).group(1).strip()
        out.append((name, body))
    return out


def test_every_rule_logs_benchmarks_and_declares_its_resources(root):
    rules = [r for p in sorted((root / "workflow" / "rules").glob("*.smk")) for r in rule_blocks(p.read_text())]
    assert len(rules) >= 12
    envs, names = set(), set()
    for name, body in rules:
        for directive in ("log:", "benchmark:", "threads:", "resources:", "conda:"):
            assert f"\n    {directive}" in f"\n{body}" or f"\n        {directive}" in f"\n{body}", (name, directive)
        res = body.split("resources:", 1)[1]
        assert "mem_mb=" in res and "runtime=" in res, name
        envs |= set(re.findall(r'conda:\s*\n\s*"([^"]+)"', body))
        names |= set(re.findall(r"conda:\s*\n\s*([A-Z_]+)", body))
    assert envs == {"../../envs/base.yaml"}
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
    assert groups == declared == {"features_{suite}_{task}_{block}", "online_{family}_{server}",
                                  "probes_{backbone}_{layer}_{target}_{split}", "diagnostic_{family}"}
