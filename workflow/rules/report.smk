# Stage 7: plots of every table and a one-page summary, gathered by `snakemake --report report.html`.


for _plot, _inputs in plot_inputs().items():

    rule:
        name:
            f"plot_{_plot}"
        input:
            **_inputs,
        output:
            report(
                f"results/plots/{_plot}.svg",
                caption=f"../report/{_plot}.rst",
                category="Plots",
            ),
        log:
            f"results/logs/report/plot_{_plot}.log",
        benchmark:
            f"results/benchmarks/report/plot_{_plot}.tsv"
        localrule: True
        conda:
            "../../envs/base.yaml"
        threads: 1
        resources:
            mem_mb=1000,
            runtime=5,
        params:
            plot=_plot,
            layer_order=LAYERS,
        script:
            "../scripts/plot.py"


rule rollout_video:
    input:
        rollouts=lambda w: expand(
            result("rollout_shard"), suite=w.suite, task=w.task, block=BLOCKS
        ),
        predictions=lambda w: [probe_path(PRIMARY, "predictions")],
    output:
        report(
            result("rollout_video"),
            caption="../report/rollout_video.rst",
            category="Videos",
        ),
    log:
        "results/logs/report/video_{suite}_{task}.log",
    benchmark:
        "results/benchmarks/report/video_{suite}_{task}.tsv"
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=1500,
        runtime=10,
    script:
        "../scripts/rollout_video.py"


rule online_filmstrip:
    input:
        replans=lambda w: result(
            "online_replans",
            family=w.family,
            server=first_server(config, w.family),
            task=w.task,
            strategy="value",
        ),
        probe=lambda w: [probe_path(online_probe(config), "probe")],
        embeddings=SCORER_EMBEDDINGS,
        checkpoint=policy_checkpoint_input,
    output:
        report(
            result("filmstrip"),
            caption="../report/filmstrip.rst",
            category="Plots",
        ),
    log:
        "results/logs/report/filmstrip_{family}_{task}.log",
    benchmark:
        "results/benchmarks/report/filmstrip_{family}_{task}.tsv"
    conda:
        ONLINE_ENV
    threads: 1
    resources:
        mem_mb=lambda w: online_mem_mb(config, "value"),
        runtime=60,
        gpu=online_gpus(config),
    params:
        job=lambda w: online_params(
            config, w.family, first_server(config, w.family), w.task, "value"
        ),
    script:
        "../scripts/online_filmstrip.py"


rule report_summary:
    input:
        tables=table_outputs() + online_outputs() + diagnostic_outputs(),
        plots=[f"results/plots/{name}.svg" for name in plot_inputs()]
        + filmstrip_outputs(),
        videos=video_outputs(),
        preflight=preflight_input,
        contrasts=(
            ["results/online/contrasts.csv"] if config["online"]["families"] else []
        ),
    output:
        md="results/report/summary.md",
        html=report(
            "results/report/summary.html",
            caption="../report/summary.rst",
            category="Summary",
        ),
        provenance="results/report/provenance.json",
    log:
        "results/logs/report/report_summary.log",
    benchmark:
        "results/benchmarks/report/report_summary.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        facts=config_facts(config, describe_source(CONFIG_SOURCE)),
        source=CONFIG_SOURCE,
    script:
        "../scripts/report_summary.py"
