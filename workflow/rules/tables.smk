# Every results/tables/* file: Table 1 (probes), Table 2 and the goal-swap tables (controls), Table 3 with
# its compute and regime tables, and the scorer diagnostic (online). CSV, Markdown and LaTeX; builders in
# vlaprobe.reporting.tables.


rule representation_table:
    input:
        [probe_path(r, "metrics") for r in probe_runs()],
    output:
        multiext("results/tables/representation", ".csv", ".md", ".tex"),
    log:
        "results/logs/tables/representation_table.log",
    benchmark:
        "results/benchmarks/tables/representation_table.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        target=lambda w: PRIMARY["target"],
    script:
        "../scripts/representation_table.py"


rule matched_pair_table:
    input:
        primary=lambda w: probe_path(PRIMARY, "predictions"),
        runs=lambda w: [probe_path(r, "predictions") for r in robustness_runs()],
    output:
        multiext("results/tables/matched_pairs", ".csv", ".md", ".tex"),
        runs="results/controls/matched_pair_runs.csv",
    log:
        "results/logs/controls/matched_pair_table.log",
    benchmark:
        "results/benchmarks/controls/matched_pair_table.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        names=[probe_name(r) for r in robustness_runs()],
        min_gap=config["controls"]["min_gap"],
        seed=config["controls"]["shuffle_seed"],
        rows=config["controls"]["rows"],
    script:
        "../scripts/matched_pair_table.py"


rule goal_swap_tables:
    input:
        goal_swap_score_files(),
    output:
        multiext("results/tables/goal_swap", ".csv", ".md", ".tex"),
        multiext("results/tables/goal_swap_tasks", ".csv", ".md", ".tex"),
    log:
        "results/logs/controls/goal_swap_tables.log",
    benchmark:
        "results/benchmarks/controls/goal_swap_tables.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    script:
        "../scripts/goal_swap_tables.py"


rule online_tables:
    input:
        episodes=online_episode_files(),
        designs=list(designs().values()),
    output:
        multiext("results/tables/online", ".csv", ".md", ".tex"),
        multiext("results/tables/online_compute", ".csv", ".md", ".tex"),
        multiext("results/tables/online_regime", ".csv", ".md", ".tex"),
        strategies="results/online/strategies.csv",
        contrasts="results/online/contrasts.csv",
    log:
        "results/logs/online/online_tables.log",
    benchmark:
        "results/benchmarks/online/online_tables.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        stems={
            t: f"results/tables/{t}"
            for t in ("online", "online_compute", "online_regime")
        },
        ceiling=config["online"]["ceiling"],
        bootstrap=config["online"]["bootstrap"],
        probe_data=[
            [f, t, what] for (f, t), what in probe_data_mismatches(config).items()
        ],
    script:
        "../scripts/online_tables.py"


rule scorer_diagnostic_table:
    input:
        [result("scorer_diagnostic", family=f, task=t) for f, t in diagnostic_units()],
    output:
        multiext("results/tables/scorer_diagnostic", ".csv", ".md", ".tex"),
    log:
        "results/logs/online/scorer_diagnostic_table.log",
    benchmark:
        "results/benchmarks/online/scorer_diagnostic_table.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        units=diagnostic_units(),
        stopping={
            k: v
            for k, v in config["online"]["diagnostic"].items()
            if k in ("states", "mixed_replans", "budget_branches")
        },
    script:
        "../scripts/scorer_diagnostic_table.py"


rule online_power_table:
    input:
        [result("online_screening", family=f, task=t) for f, t in screening_units()],
    output:
        multiext("results/tables/online_power", ".csv", ".md", ".tex"),
    log:
        "results/logs/online/online_power_table.log",
    benchmark:
        "results/benchmarks/online/online_power_table.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    params:
        planned=planned_units(config),
    script:
        "../scripts/online_power_table.py"
