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


rule report_summary:
    input:
        tables=table_outputs() + online_outputs() + diagnostic_outputs(),
        plots=[f"results/plots/{name}.svg" for name in plot_inputs()],
    output:
        md="results/report/summary.md",
        html=report(
            "results/report/summary.html",
            caption="../report/summary.rst",
            category="Summary",
        ),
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
        facts=config_facts(config),
    script:
        "../scripts/report_summary.py"
