# Stage 1: the real LIBERO simulator produces mixed successful and failed trajectories as frame tables.


rule rollout_shard:
    input:
        preflight=preflight_input,
        checkpoint=policy_checkpoint_input,
    output:
        result("rollout_shard"),
    log:
        "results/logs/rollouts/{suite}/{task}/block{block}.log",
    benchmark:
        "results/benchmarks/rollouts/{suite}/{task}/block{block}.tsv"
    priority: FIRST
    conda:
        POLICY_ENV
    threads: 1
    resources:
        mem_mb=policy_mem_mb(config),
        runtime=60,
        gpu=policy_gpus(config),
    params:
        job=lambda w: rollout_params(config, w.suite, w.task, int(w.block)),
    script:
        "../scripts/rollout_shard.py"


rule rollout_summary:
    input:
        rollout_shards(),
    output:
        "results/rollouts/summary.csv",
    log:
        "results/logs/rollouts/summary.log",
    benchmark:
        "results/benchmarks/rollouts/summary.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    script:
        "../scripts/rollout_summary.py"


# On request only (`snakemake --sdm conda results/lerobot/<suite>`): LeRobot's dataset API runs in the `vla`
# environment, which the CPU default does not need.
rule lerobot_dataset:
    input:
        rollout_shards(),
    output:
        directory(result("lerobot_dataset")),
    log:
        "results/logs/lerobot/{suite}.log",
    benchmark:
        "results/benchmarks/lerobot/{suite}.tsv"
    wildcard_constraints:
        suite=SUITE,
    conda:
        "../../envs/vla.yaml"
    # LeRobot encodes the cameras of an episode in parallel processes.
    threads: 2
    resources:
        mem_mb=4000,
        runtime=60,
    script:
        "../scripts/lerobot_dataset.py"
