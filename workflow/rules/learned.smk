# Stage 0b: the learned imitation policy. The scripted experts demonstrate every task, EfficientNet-Lite0
# reads their agent view, and one job trains the flow-matching policy that rollouts, online jobs and the
# learned_policy backbone then read (only where the config's policy or a backbone uses its checkpoint).


rule demo_rollout_shard:
    output:
        result("demo_shard"),
    log:
        "results/logs/demos/{suite}/{task}/block{block}.log",
    benchmark:
        "results/benchmarks/demos/{suite}/{task}/block{block}.tsv"
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=60,
    params:
        job=lambda w: demo_params(config, w.suite, w.task, int(w.block)),
    script:
        "../scripts/rollout_shard.py"


rule demo_feature_shard:
    input:
        result("demo_shard"),
    output:
        [result("demo_feature_shard", layer=la) for la in DEMO_LAYERS],
    log:
        "results/logs/demos/features/{suite}/{task}/block{block}.log",
    benchmark:
        "results/benchmarks/demos/features/{suite}/{task}/block{block}.tsv"
    conda:
        "../../envs/base.yaml"
    threads: 2
    resources:
        mem_mb=3000,
        runtime=30,
    params:
        backbone={
            "name": "efficientnet_lite0",
            "kind": "efficientnet_lite0",
            "layers": DEMO_LAYERS,
        },
        layers=DEMO_LAYERS,
        batch_size=config["features"]["batch_size"],
    script:
        "../scripts/feature_shard.py"


rule train_policy:
    input:
        **{f"features_{la}": demo_feature_shards(la) for la in DEMO_LAYERS},
        demos=demo_shards(),
    output:
        checkpoint=result("policy_checkpoint"),
        training=result("policy_training"),
    log:
        "results/logs/policies/learned.log",
    benchmark:
        "results/benchmarks/policies/learned.tsv"
    conda:
        "../../envs/base.yaml"
    threads: config["learned"]["threads"]
    resources:
        mem_mb=6000,
        runtime=180,
    params:
        model=learned_model_params(config),
        layers=DEMO_LAYERS,
        # the checkpoint depends on torch's threads: the setting, not the scheduler's grant, decides them
        threads=config["learned"]["threads"],
    script:
        "../scripts/train_policy.py"
