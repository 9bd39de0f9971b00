# Stage 4: shortcut controls of the probes: matched pairs with a label-shuffle control, goal swaps.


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


rule goal_swap_scores:
    input:
        probes=lambda w: [
            probe_path(r, "probe") for r in probe_runs(w.backbone, w.layer)
        ],
        shards=lambda w: feature_shards("goal_swap", [w.backbone], [w.layer]),
    output:
        "results/controls/goal_swap/{backbone}/{layer}.parquet",
    log:
        "results/logs/controls/goal_swap/{backbone}/{layer}.log",
    benchmark:
        "results/benchmarks/controls/goal_swap/{backbone}/{layer}.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        probe_keys=lambda w: [
            [r["target"], r["split"], r["seed"]]
            for r in probe_runs(w.backbone, w.layer)
        ],
    script:
        "../scripts/goal_swap_scores.py"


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
