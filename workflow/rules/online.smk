# Stage 6: best-of-K online selection, one job per (family, server, task, strategy), merged into tables.


rule online_episodes:
    input:
        probe=online_probe_input,
    output:
        episodes="results/online/{family}/{server}/{task}/{strategy}.parquet",
        replans="results/online/{family}/{server}/{task}/{strategy}.replans.parquet",
    log:
        "results/logs/online/{family}/{server}/{task}/{strategy}.log",
    benchmark:
        "results/benchmarks/online/{family}/{server}/{task}/{strategy}.tsv"
    # One cluster submission per seed block (with the slurm profile's group-components).
    group:
        "online_{family}_{server}"
    conda:
        ONLINE_ENV
    threads: config["online"]["threads"]
    resources:
        mem_mb=online_mem_mb(config),
        runtime=240,
        gpu=online_gpus(config),
    params:
        job=lambda w: online_job(config, w.family, w.server, w.task, w.strategy),
    script:
        "../scripts/online_episodes.py"


rule online_tables:
    input:
        online_episode_files(),
    output:
        multiext("results/tables/online", ".csv", ".md", ".tex"),
        multiext("results/tables/online_compute", ".csv", ".md", ".tex"),
        multiext("results/tables/online_regime", ".csv", ".md", ".tex"),
        strategies="results/online/strategies.csv",
        contrasts="results/online/contrasts.csv",
    log:
        "results/logs/online/online_tables.log",
    benchmark:
        "results/benchmarks/online/online_tables.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        ceiling=config["online"]["ceiling"],
        bootstrap=config["online"]["bootstrap"],
        probe_data=[
            [f, t, what] for (f, t), what in probe_data_mismatches(config).items()
        ],
    script:
        "../scripts/online_tables.py"


rule scorer_diagnostic:
    input:
        probe=lambda w: [probe_path(online_probe(config), "probe")],
    output:
        "results/online/diagnostic/{family}/{task}.parquet",
    log:
        "results/logs/online/diagnostic/{family}/{task}.log",
    benchmark:
        "results/benchmarks/online/diagnostic/{family}/{task}.tsv"
    group:
        "diagnostic_{family}"
    conda:
        ONLINE_ENV
    threads: config["online"]["threads"]
    resources:
        mem_mb=online_mem_mb(config),
        runtime=240,
        gpu=online_gpus(config),
    params:
        job=lambda w: diagnostic_job(config, w.family, w.task),
    script:
        "../scripts/scorer_diagnostic.py"


rule scorer_diagnostic_table:
    input:
        [f"results/online/diagnostic/{f}/{t}.parquet" for f, t in diagnostic_units()],
    output:
        multiext("results/tables/scorer_diagnostic", ".csv", ".md", ".tex"),
    log:
        "results/logs/online/scorer_diagnostic_table.log",
    benchmark:
        "results/benchmarks/online/scorer_diagnostic_table.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        units=diagnostic_units(),
    script:
        "../scripts/scorer_diagnostic_table.py"
