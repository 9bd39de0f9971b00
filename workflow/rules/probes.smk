# Stage 3: seeded standardized ridge probes, one job per (backbone layer, target, split, seed).


rule probe_fit:
    input:
        features=lambda w: expand(
            "results/features/{backbone}/{layer}/{suite}/{task}/block{block}.parquet",
            backbone=w.backbone,
            layer=w.layer,
            suite=SUITE,
            task=TASKS,
            block=BLOCKS,
        ),
        rollouts=rollout_shards(),
    output:
        probe="results/probes/{backbone}/{layer}/{target}/{split}/seed{seed}/probe.npz",
        metrics="results/probes/{backbone}/{layer}/{target}/{split}/seed{seed}/metrics.json",
        predictions="results/probes/{backbone}/{layer}/{target}/{split}/seed{seed}/predictions.parquet",
    log:
        "results/logs/probes/{backbone}/{layer}/{target}/{split}/seed{seed}.log",
    benchmark:
        "results/benchmarks/probes/{backbone}/{layer}/{target}/{split}/seed{seed}.tsv"
    # One cluster submission per probe seed sweep (with the slurm profile's group-components).
    group:
        "probes_{backbone}_{layer}_{target}_{split}"
    conda:
        "../../envs/base.yaml"
    threads: config["probes"]["threads"]
    resources:
        mem_mb=4000,
        runtime=30,
    params:
        info=lambda w: probe_info(config, w.backbone, w.layer),
        settings=lambda w: probe_settings(config, w.target, w.split, w.seed),
    script:
        "../scripts/probe_fit.py"
