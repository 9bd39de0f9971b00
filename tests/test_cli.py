"""The CLI's error paths, in process: every command's bad input is one stderr line naming the culprit and
exit status 2 (``--debug`` re-raises), and nothing is written."""

from __future__ import annotations

import pytest
import yaml

from vlaprobe.cli import main
from vlaprobe.hub import ModelNotFoundError

pytestmark = pytest.mark.sim  # the module's tier: steps the real LIBERO simulator


@pytest.fixture
def config(tiny_config, tmp_path):
    """The tiny config plus two backbones whose models are not on this machine."""
    cfg = yaml.safe_load(tiny_config.read_text())
    cfg["backbones"] += [
        {"name": "dino", "kind": "dinov2", "model": str(tmp_path / "no_dinov2")},
        {"name": "smol", "kind": "smolvla", "model": str(tmp_path / "no_smolvla")},
    ]
    cfg["sim"]["render_quality"] = "libero"  # what a smolvla checkpoint needs (the config check refuses fast)
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return str(path)


def one_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vlaprobe: error: "), err
    return err[0]


def test_each_command_names_its_bad_input(config, tmp_path, capsys):
    out = tmp_path / "out"
    listed = tmp_path / "listed.yaml"
    listed.write_text("- suite: libero_goal\n")  # a list at the top: nothing to layer over the config
    cases = [
        (
            [
                "rollout",
                "--config",
                config,
                "--task",
                "nope",
                "--block",
                "0",
                "--out",
                str(out / "r.parquet"),
            ],
            "unknown task 'nope'",
        ),
        (
            [
                "rollout",
                "--config",
                config,
                "--task",
                "turn_on_the_stove",
                "--block",
                "9",
                "--out",
                str(out / "r.parquet"),
            ],
            "block 9 out of range",
        ),
        (
            [
                "probe",
                "--config",
                config,
                "--backbone",
                "proprio",
                "--layer",
                "features",
                "--target",
                "value_mc",
                "--split",
                "demo",
                "--seed",
                "0",
                "--results",
                str(tmp_path / "no_results"),
                "--out-dir",
                str(out),
            ],
            f"no shard at {tmp_path / 'no_results'}",
        ),
        (
            [
                "online",
                "--config",
                config,
                "--family",
                "tiny",
                "--server",
                "s1",
                "--task",
                "turn_on_the_stove",
                "--strategy",
                "value",
                "--out",
                str(out / "o.parquet"),
            ],
            "pass --probe",
        ),
        (["check-rollouts", str(tmp_path / "absent.parquet")], "absent.parquet"),
        (
            ["rescue", "--config", config, "--task", "nope", "--out", str(out / "r.csv")],
            "unknown task 'nope'",
        ),
        (
            ["calibrate", "--config", config, "--task", "nope", "--out", str(out / "c.csv")],
            "unknown task 'nope'",
        ),
        (
            ["regime", "--config", config, "--family", "nope", "--out", str(out / "g.csv")],
            "no online family 'nope'",
        ),
        (["check-config", "--config", str(tmp_path / "absent.yaml")], "absent.yaml"),
        (
            ["check-config", "--config", config, str(listed)],
            "listed.yaml: a config must be a mapping, got list",
        ),
    ]
    for argv, culprit in cases:
        assert culprit in one_error(capsys, argv), argv
    assert not out.exists()


def test_missing_models_and_extras_are_one_line(config, rollout, tmp_path, capsys):
    """A model that is not on this machine and a VLA without the `vla` extra: a message, not a traceback."""
    out = tmp_path / "feats"
    msg = one_error(
        capsys,
        [
            "features",
            "--config",
            config,
            "--backbone",
            "dino",
            "--rollout",
            str(rollout),
            "--out-dir",
            str(out),
        ],
    )
    assert "no_dinov2" in msg and "does not exist" in msg
    try:
        import lerobot  # noqa: F401
    except ImportError:
        msg = one_error(
            capsys,
            [
                "features",
                "--config",
                config,
                "--backbone",
                "smol",
                "--rollout",
                str(rollout),
                "--out-dir",
                str(out),
            ],
        )
        assert "LeRobot" in msg and "vla" in msg
    assert not out.exists() or not any(out.iterdir())
    with pytest.raises(ModelNotFoundError):
        main(
            [
                "--debug",
                "features",
                "--config",
                config,
                "--backbone",
                "dino",
                "--rollout",
                str(rollout),
                "--out-dir",
                str(out),
            ]
        )


def test_results_are_not_replaced_without_force(config, tmp_path, capsys):
    """A command whose output exists stops before any work unless --force; the file is untouched."""
    probe_dir = tmp_path / "probe"
    probe_dir.mkdir()
    (probe_dir / "metrics.json").write_text("{}")
    argv = [
        "probe",
        "--config",
        config,
        "--backbone",
        "proprio",
        "--layer",
        "features",
        "--target",
        "value_mc",
        "--split",
        "demo",
        "--seed",
        "0",
        "--results",
        str(tmp_path / "no_results"),
        "--out-dir",
        str(probe_dir),
    ]
    assert "metrics.json exists" in one_error(capsys, argv) and "--force" in one_error(capsys, argv)
    assert "no shard at" in one_error(capsys, [*argv, "--force"])  # past the check, to the missing inputs
    regime_out = tmp_path / "regime.csv"
    (tmp_path / "regime_summary.csv").write_text("x")
    assert "regime_summary.csv exists" in one_error(
        capsys, ["regime", "--config", config, "--family", "tiny", "--units", "1", "--out", str(regime_out)]
    )
    assert (probe_dir / "metrics.json").read_text() == "{}" and not regime_out.exists()


def test_arguments_outside_their_range_are_one_line_before_any_work(config, tmp_path, capsys):
    out = tmp_path / "out"
    cases = [
        (
            [
                "rescue",
                "--config",
                config,
                "--task",
                "turn_on_the_stove",
                "--K",
                "0",
                "--out",
                str(out / "r.csv"),
            ],
            "argument --K: 0 is below 1",
        ),
        (
            [
                "rescue",
                "--config",
                config,
                "--task",
                "turn_on_the_stove",
                "--points",
                "1.5",
                "--out",
                str(out / "r.csv"),
            ],
            "argument --points: 1.5 is neither 'phases' nor a fraction in [0, 1]",
        ),
        (
            ["calibrate", "--config", config, "--n-init", "0", "--out", str(out / "c.csv")],
            "argument --n-init: 0 is below 1",
        ),
        (
            ["calibrate", "--config", config, "--temperatures", "nan", "--out", str(out / "c.csv")],
            "argument --temperatures: nan is not a finite number",
        ),
        (
            ["regime", "--config", config, "--family", "tiny", "--units", "0", "--out", str(out / "g.csv")],
            "argument --units: 0 is below 1",
        ),
        (
            [
                "regime",
                "--config",
                config,
                "--family",
                "tiny",
                "--strategies",
                "value",
                "--out",
                str(out / "g.csv"),
            ],
            "among the strategies that need no probe",
        ),
        (
            [
                "online",
                "--config",
                config,
                "--family",
                "tiny",
                "--server",
                "nope",
                "--task",
                "turn_on_the_stove",
                "--strategy",
                "greedy",
                "--out",
                str(out / "o.parquet"),
            ],
            "no server 'nope' in online family 'tiny'",
        ),
        (
            [
                "online",
                "--config",
                config,
                "--family",
                "tiny",
                "--server",
                "s1",
                "--task",
                "put_the_bowl_on_the_stove",
                "--strategy",
                "greedy",
                "--out",
                str(out / "o.parquet"),
            ],
            "task 'put_the_bowl_on_the_stove' is not one of online family 'tiny''s tasks",
        ),
        (
            [
                "online",
                "--config",
                config,
                "--family",
                "tiny",
                "--server",
                "s1",
                "--task",
                "turn_on_the_stove",
                "--strategy",
                "reward_only",
                "--out",
                str(out / "o.parquet"),
            ],
            "is not one of online family 'tiny''s strategies",
        ),
    ]
    for argv, culprit in cases:
        assert culprit in one_error(capsys, argv), argv
    assert not out.exists()


def test_an_online_probe_that_is_no_probe_names_its_file(config, tmp_path, capsys):
    junk = tmp_path / "probe.npz"
    junk.write_text("not a probe")
    msg = one_error(
        capsys,
        [
            "online",
            "--config",
            config,
            "--family",
            "tiny",
            "--server",
            "s1",
            "--task",
            "turn_on_the_stove",
            "--strategy",
            "value",
            "--probe",
            str(junk),
            "--out",
            str(tmp_path / "o.parquet"),
        ],
    )
    assert f"{junk}: not a probe file" in msg and not (tmp_path / "o.parquet").exists()


def test_the_replans_table_lies_beside_the_episodes_whatever_the_directory_is_called():
    from vlaprobe.cli import _replans_path

    assert _replans_path("/runs/x.parquet.d/value.parquet") == "/runs/x.parquet.d/value.replans.parquet"
    assert _replans_path("value") == "value.replans.parquet"


def test_outputs_that_cannot_be_written_are_refused_before_any_work(config, tmp_path, capsys):
    """A directory as --out, a file as --out-dir or as a parent, another format, a rollout shard written to
    another task's DAG path: one line before anything runs."""
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("x")
    stove = ["rollout", "--config", config, "--task", "turn_on_the_stove", "--block", "0", "--out"]
    cases = [
        ([*stove, str(tmp_path / "adir")], "a directory; give the file to write"),
        ([*stove, str(tmp_path / "afile" / "x.parquet")], "is a file, not a directory"),
        ([*stove, str(tmp_path / "shard.csv")], "rollout writes .parquet"),
        (
            [*stove, str(tmp_path / "results/rollouts/libero_goal/put_the_bowl_on_the_stove/block0.parquet")],
            "the DAG path of task 'put_the_bowl_on_the_stove', but this job's is task 'turn_on_the_stove'",
        ),
        (
            [
                "features",
                "--config",
                config,
                "--backbone",
                "proprio",
                "--rollout",
                str(tmp_path / "r.parquet"),
                "--out-dir",
                str(tmp_path / "afile"),
            ],
            "a file, not a directory",
        ),
        (
            [
                "probe",
                "--config",
                config,
                "--backbone",
                "proprio",
                "--layer",
                "head",
                "--out-dir",
                str(tmp_path / "p"),
            ],
            "--layer 'head': backbone 'proprio' writes no such layer; its layers: features",
        ),
        (
            [
                "rescue",
                "--config",
                config,
                "--task",
                "turn_on_the_stove",
                "--h",
                "11",
                "--out",
                str(tmp_path / "r.csv"),
            ],
            "--h 11: more actions per replan than the policy's chunk of 10 (policy.chunk_size)",
        ),
    ]
    for argv, culprit in cases:
        assert culprit in one_error(capsys, argv), argv
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile", "config.yaml"]


def test_check_rollouts_refuses_a_shard_given_twice(rollout, capsys):
    assert "is given twice" in one_error(capsys, ["check-rollouts", str(rollout), str(rollout)])


def test_an_online_job_is_written_where_its_path_names_it_and_reads_only_the_probe_it_uses(
    config, tmp_path, capsys
):
    online = [
        "online",
        "--config",
        config,
        "--family",
        "tiny",
        "--server",
        "s1",
        "--task",
        "turn_on_the_stove",
    ]
    other = tmp_path / "results" / "online" / "tiny" / "s2" / "turn_on_the_stove" / "random.parquet"
    assert "the DAG path of server 's2', but this job's is server 's1'" in one_error(
        capsys, [*online, "--strategy", "random", "--out", str(other)]
    )
    assert "--probe: strategy 'greedy' scores no candidate" in one_error(
        capsys,
        [
            *online,
            "--strategy",
            "greedy",
            "--probe",
            str(tmp_path / "p.npz"),
            "--out",
            str(tmp_path / "g.parquet"),
        ],
    )
    assert "--temperatures: each once" in one_error(
        capsys,
        ["calibrate", "--config", config, "--temperatures", "1", "1", "--out", str(tmp_path / "c.csv")],
    )
    assert "--seed 1111: a server seed of the config (s1)" in one_error(
        capsys,
        [
            "regime",
            "--config",
            config,
            "--family",
            "tiny",
            "--seed",
            "1111",
            "--out",
            str(tmp_path / "r.csv"),
        ],
    )
    assert not list(tmp_path.rglob("*.parquet")) and not list(tmp_path.rglob("*.csv"))


def test_a_results_page_needs_a_runs_provenance_and_tables(tmp_path, capsys):
    run = tmp_path / "results"
    (run / "report").mkdir(parents=True)
    assert "no section table9 of a results page; its sections: representation," in one_error(
        capsys, ["results-page", "--results", str(run), "--out", str(tmp_path / "p"), "--sections", "table9"]
    )
    assert "provenance.json: run the workflow" in one_error(
        capsys, ["results-page", "--results", str(tmp_path), "--out", str(tmp_path / "page")]
    )
    (run / "report" / "provenance.json").write_text("not json")
    assert "provenance.json: not a run's provenance record" in one_error(
        capsys, ["results-page", "--results", str(run), "--out", str(tmp_path / "page")]
    )
    (run / "report" / "provenance.json").write_text("{}")
    assert "not a run's provenance record" in one_error(
        capsys, ["results-page", "--results", str(run), "--out", str(tmp_path / "page")]
    )


def test_check_config_layers_files_with_the_snakefiles_reader(capsys):
    """`check-config --config A B` checks the config that `snakemake --configfile A B` runs (both read it with
    ``workflow_config``): the diagnostic overlay over the default changes only the diagnostic's growth keys,
    and the overlay alone is refused."""
    from pathlib import Path

    from vlaprobe.config import load_config, workflow_config

    root = Path(__file__).resolve().parents[1]
    base, overlay = str(root / "config" / "config.yaml"), str(root / "config" / "diagnostic.yaml")
    assert main(["check-config", "--config", base, overlay]) == 0
    out = capsys.readouterr().out
    layered, source = workflow_config([base, overlay])
    assert f"(effective config sha {source['sha']})" in out and " + " in out
    default = load_config(base)
    assert source["sha"] != workflow_config([base])[1]["sha"]
    grown = {
        k: v
        for k, v in layered["online"]["diagnostic"].items()
        if default["online"]["diagnostic"].get(k) != v
    }
    assert set(grown) == {"states", "mixed_replans", "budget_branches"}, grown
    assert {k: v for k, v in layered.items() if k != "online"} == {
        k: v for k, v in default.items() if k != "online"
    }
    assert layered["online"]["families"] == default["online"]["families"]
    assert "'suite' is a required property" in one_error(capsys, ["check-config", "--config", overlay])


def test_the_powered_overlay_has_the_power_it_claims_at_the_published_discordance():
    """config/powered.yaml over the default: one family, the four strategies, a two-sided design, and enough
    pooled units for 80% power at 15 points at the discordance the published default run's screening saw
    (docs/results/default, the power table's pooled hard3 row)."""
    import re
    from pathlib import Path

    from vlaprobe.config import planned_units, workflow_config
    from vlaprobe.stats import mcnemar_power

    root = Path(__file__).resolve().parents[1]
    cfg, _ = workflow_config([root / "config" / "config.yaml", root / "config" / "powered.yaml"])
    (family,) = cfg["online"]["families"]
    assert family["strategies"] == ["greedy", "random", "value", "reward_only"]
    assert family["design"]["primary"] == "value-random" and family["design"]["alternative"] == "two-sided"
    assert cfg["online"]["diagnostic"]["families"] == []
    page = (root / "docs" / "results" / "default" / "index.md").read_text()
    power = page[page.index("## Power before compute") :]
    row = re.search(r"^\| hard3 \| all \| (\d+) \| (\d+) \| ([0-9.]+) \|", power, re.M)
    assert row, "the published default run has a pooled hard3 row in its power table"
    q = float(row.group(3))
    pooled = planned_units(cfg)[family["name"]] * len(family["tasks"])
    assert mcnemar_power(pooled, (q + 0.15) / 2, (q - 0.15) / 2) >= 0.8
    assert mcnemar_power(int(row.group(1)), (q + 0.15) / 2, (q - 0.15) / 2) < 0.8  # what the default runs
