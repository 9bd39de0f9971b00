# Stage 0: the preflight, greedy episodes of a ceiling task with the configured policy (VLA policies by
# default); every rollout, online and diagnostic job waits for it, and a policy below the floor stops them.


rule policy_preflight:
    input:
        checkpoint=policy_checkpoint_input,
    output:
        report(
            result("preflight"),
            caption="../report/preflight.rst",
            category="Preflight",
        ),
    log:
        "results/logs/preflight/policy.log",
    benchmark:
        "results/benchmarks/preflight/policy.tsv"
    conda:
        POLICY_ENV
    threads: 1
    resources:
        mem_mb=policy_mem_mb(config),
        runtime=60,
        gpu=policy_gpus(config),
    params:
        job=lambda w: preflight_params(config),
    script:
        "../scripts/policy_preflight.py"
