# Stage 5: the paper's tables from probe outputs (CSV, Markdown, LaTeX under results/tables/).


rule representation_table:
    input:
        [probe_path(r, "metrics") for r in probe_runs()],
    output:
        multiext("results/tables/representation", ".csv", ".md", ".tex"),
    log:
        "results/logs/tables/representation_table.log",
    benchmark:
        "results/benchmarks/tables/representation_table.tsv"
    # Seconds of work: runs where snakemake runs, never submitted to a cluster.
    localrule: True
    conda:
        "../../envs/base.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        target=lambda w: PRIMARY["target"],
    script:
        "../scripts/representation_table.py"
