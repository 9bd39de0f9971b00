# Stage 2: per-backbone feature shards of every rollout shard, one file per layer (rows 1:1 with frames).
# One rule per configured backbone, so that one job writes all layers of its backbone. A composite backbone
# whose parts are configured backbones too fuses their shards (part_inputs) instead of rerunning them, and a
# sentence backbone's shards read the suite's instruction embeddings (embedding_inputs), computed once.


for _name in TEXT_BACKBONES:

    rule:
        name:
            f"instruction_embeddings_{_name}"
        input:
            backbone_checkpoint_input(_name),
        output:
            result("instruction_embeddings", backbone=_name),
        log:
            f"results/logs/instructions/{_name}/{{suite}}.log",
        benchmark:
            f"results/benchmarks/instructions/{_name}/{{suite}}.tsv"
        wildcard_constraints:
            suite=SUITE,
        conda:
            BACKBONE_ENVS[_name]
        threads: THREADS[_name]
        resources:
            mem_mb=RESOURCES[_name]["mem_mb"],
            runtime=RESOURCES[_name]["runtime"],
            gpu=GPUS[_name],
        params:
            backbone=backbone_entry(config, _name),
            instructions=suite_instructions(config),
            threads=THREADS[_name],  # its floats depend on it: a new count reruns the table
        script:
            "../scripts/instruction_embeddings.py"


for _name, _layers in LAYERS.items():

    rule:
        name:
            f"feature_shard_{_name}"
        input:
            result("rollout_shard"),
            backbone_checkpoint_input(_name),
            **part_inputs(_name, "features"),
            **embedding_inputs(_name),
        output:
            [
                result("feature_shard", stage="features", backbone=_name, layer=la)
                for la in _layers
            ],
        log:
            f"results/logs/features/{_name}/{{suite}}/{{task}}/block{{block}}.log",
        benchmark:
            f"results/benchmarks/features/{_name}/{{suite}}/{{task}}/block{{block}}.tsv"
        priority: backbone_priority(_name)
        # Every backbone's shards of one rollout shard: one cluster submission.
        group:
            "features_{suite}_{task}_{block}"
        conda:
            BACKBONE_ENVS[_name]
        threads: THREADS[_name]
        resources:
            mem_mb=RESOURCES[_name]["mem_mb"],
            runtime=RESOURCES[_name]["runtime"],
            gpu=GPUS[_name],
        params:
            backbone=backbone_entry(config, _name),
            layers=list(_layers),
            batch_size=backbone_batch_size(config, _name),
        script:
            "../scripts/feature_shard.py"


# Goal-swap shards: a seeded subset of frames under every other instruction of the suite.
for _name in goal_swap_backbones(config):

    rule:
        name:
            f"goal_swap_shard_{_name}"
        input:
            result("rollout_shard"),
            backbone_checkpoint_input(_name),
            **part_inputs(_name, "goal_swap"),
            **embedding_inputs(_name),
        output:
            [
                result("feature_shard", stage="goal_swap", backbone=_name, layer=la)
                for la in LAYERS[_name]
            ],
        log:
            f"results/logs/goal_swap/{_name}/{{suite}}/{{task}}/block{{block}}.log",
        benchmark:
            f"results/benchmarks/goal_swap/{_name}/{{suite}}/{{task}}/block{{block}}.tsv"
        # Every backbone's shards of one rollout shard: one cluster submission.
        group:
            "features_{suite}_{task}_{block}"
        conda:
            BACKBONE_ENVS[_name]
        threads: THREADS[_name]
        resources:
            mem_mb=RESOURCES[_name]["mem_mb"],
            runtime=RESOURCES[_name]["runtime"],
            gpu=GPUS[_name],
        params:
            backbone=backbone_entry(config, _name),
            layers=list(LAYERS[_name]),
            batch_size=backbone_batch_size(config, _name),
            instructions=suite_instructions(config),
            frames=config["goal_swap"]["frames"],
            seed=config["goal_swap"]["seed"],
        script:
            "../scripts/goal_swap_shard.py"
