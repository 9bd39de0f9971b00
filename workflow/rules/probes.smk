# Stage 3: seeded standardized ridge probes, one job per (backbone layer, target, split, seed).


rule probe_fit:
    input:
        features=lambda w: feature_shards(backbones=[w.backbone], layers=[w.layer]),
        rollouts=rollout_shards(),
    output:
        **{kind: result("probe_output", kind=kind) for kind in PROBE_OUTPUTS},
    log:
        "results/logs/probes/{backbone}/{layer}/{target}/{split}/seed{seed}.log",
    benchmark:
        "results/benchmarks/probes/{backbone}/{layer}/{target}/{split}/seed{seed}.tsv"
    priority: probe_priority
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
