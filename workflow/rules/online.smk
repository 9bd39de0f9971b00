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
    script:
        "../scripts/online_tables.py"
