# Stage 2: per-backbone feature shards of every rollout shard, one file per layer (rows 1:1 with frames).
# One rule per configured backbone, so that one job writes all layers of its backbone.

for _name, _layers in LAYERS.items():

    rule:
        name:
            f"feature_shard_{_name}"
        input:
            "results/rollouts/{suite}/{task}/block{block}.parquet",
        output:
            expand(
                "results/features/{backbone}/{layer}/{{suite}}/{{task}}/block{{block}}.parquet",
                backbone=_name,
                layer=_layers,
            ),
        log:
            f"results/logs/features/{_name}/{{suite}}/{{task}}/block{{block}}.log",
        benchmark:
            f"results/benchmarks/features/{_name}/{{suite}}/{{task}}/block{{block}}.tsv"
        conda:
            "../../envs/base.yaml"
        threads: THREADS[_name]
        resources:
            mem_mb=3000,
            runtime=30,
        params:
            backbone=backbone_entry(config, _name),
            layers=list(_layers),
            batch_size=config["features"]["batch_size"],
            threads=THREADS[_name],
        script:
            "../scripts/feature_shard.py"
