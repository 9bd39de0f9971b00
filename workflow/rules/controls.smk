# Stage 4: shortcut controls of the probes: goal-swap scores per probed layer (Table 2 and the goal-swap
# tables are built in tables.smk).


rule goal_swap_scores:
    input:
        probes=lambda w: [
            probe_path(r, "probe") for r in probe_runs(w.backbone, w.layer)
        ],
        shards=lambda w: feature_shards("goal_swap", [w.backbone], [w.layer]),
    output:
        result("goal_swap_scores"),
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
