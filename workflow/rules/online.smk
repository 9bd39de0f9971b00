# Stage 6: best-of-K online selection, one job per (family, server, task, strategy), and the scorer
# diagnostic per (family, task): its rescue branches (no probe needed), then their scoring; the tables are
# built in tables.smk.


rule online_episodes:
    input:
        probe=online_probe_input,
        screening=screening_input,
        design=design_input,
        embeddings=scorer_embedding_input,
        preflight=preflight_input,
        checkpoint=policy_checkpoint_input,
    output:
        episodes=result("online_episodes"),
        replans=result("online_replans"),
    log:
        "results/logs/online/{family}/{server}/{task}/{strategy}.log",
    benchmark:
        "results/benchmarks/online/{family}/{server}/{task}/{strategy}.tsv"
    priority: online_priority
    # One cluster submission per seed block (with the slurm profile's group-components).
    group:
        "online_{family}_{server}"
    conda:
        ONLINE_ENV
    threads: lambda w: online_threads(config, w.strategy)
    resources:
        mem_mb=lambda w: online_mem_mb(config, w.strategy),
        runtime=240,
        gpu=online_gpus(config),
    params:
        job=lambda w: online_params(config, w.family, w.server, w.task, w.strategy),
    script:
        "../scripts/online_episodes.py"


rule rescue_branches:
    input:
        preflight=preflight_input,
        checkpoint=policy_checkpoint_input,
    output:
        table=result("rescue_branches"),
        ends=result("rescue_ends"),
    log:
        "results/logs/online/rescue/{family}/{task}.log",
    benchmark:
        "results/benchmarks/online/rescue/{family}/{task}.tsv"
    # the longest jobs of a run: they need no probe, so they start beside the rollouts' tail
    priority: EARLY
    # its own submission: a group waits for every member's inputs, and these need no probe
    group:
        "rescue_{family}"
    conda:
        POLICY_ENV
    threads: config["online"]["threads"]
    resources:
        mem_mb=policy_mem_mb(config),
        runtime=rescue_runtime(config),
        gpu=policy_gpus(config),
    params:
        job=lambda w: diagnostic_params(config, w.family, w.task),
    script:
        "../scripts/rescue_branches.py"


rule scorer_diagnostic:
    input:
        probe=lambda w: [probe_path(online_probe(config), "probe")],
        embeddings=SCORER_EMBEDDINGS,
        branches=result("rescue_branches"),
        ends=result("rescue_ends"),
    output:
        result("scorer_diagnostic"),
    log:
        "results/logs/online/diagnostic/{family}/{task}.log",
    benchmark:
        "results/benchmarks/online/diagnostic/{family}/{task}.tsv"
    group:
        "diagnostic_{family}"
    conda:
        BACKBONE_ENVS.get(SCORER, POLICY_ENV)
    threads: config["online"]["threads"]
    resources:
        mem_mb=RESOURCES.get(SCORER, LIGHT_JOB)["mem_mb"],
        runtime=30,
        gpu=GPUS.get(SCORER, 0),
    params:
        scoring=lambda w: diagnostic_scoring_params(config, w.family, w.task),
    script:
        "../scripts/scorer_diagnostic.py"


# Power before compute: paired greedy and random units of a family's tasks, physics only (no probe, no
# render), which the power table prices the family's design with; value jobs wait for them.
rule online_screening:
    input:
        preflight=preflight_input,
        checkpoint=policy_checkpoint_input,
    output:
        result("online_screening"),
    log:
        "results/logs/online/screening/{family}/{task}.log",
    benchmark:
        "results/benchmarks/online/screening/{family}/{task}.tsv"
    priority: EARLY
    # one submission per family: its tasks' screenings are short and need nothing but the policy
    group:
        "screening_{family}"
    conda:
        POLICY_ENV
    threads: 1
    resources:
        mem_mb=policy_mem_mb(config),
        runtime=120,
        gpu=policy_gpus(config),
    params:
        job=lambda w: screening_params(config, w.family, w.task),
    script:
        "../scripts/online_screening.py"


# A family's declared design, with its hash, before any of its online jobs: refused once episodes of the
# family exist under another design.
rule online_design:
    output:
        result("online_design"),
    log:
        "results/logs/online/design/{family}.log",
    benchmark:
        "results/benchmarks/online/design/{family}.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    params:
        design=lambda w: design_params(config, w.family),
    script:
        "../scripts/online_design.py"
