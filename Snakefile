# vlaprobe: probing-to-selection on frozen robot policies. Thin: config, validation, stage rules, targets.
from snakemake.utils import min_version

min_version("9.0")


# No `configfile:` directive: Snakemake would merge config/config.yaml under every --configfile. The config is
# the --configfile given, or config/config.yaml where none is (workflow/rules/common.smk, config.workflow_config).


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/learned.smk"
include: "workflow/rules/preflight.smk"
include: "workflow/rules/rollouts.smk"
include: "workflow/rules/features.smk"
include: "workflow/rules/probes.smk"
include: "workflow/rules/controls.smk"
include: "workflow/rules/tables.smk"
include: "workflow/rules/online.smk"
include: "workflow/rules/report.smk"


rule all:
    default_target: True
    input:
        [result("policy_checkpoint"), result("policy_training")]
        if trains_policy(config)
        else [],
        rollout_shards(),
        "results/rollouts/summary.csv",
        feature_shards(),
        feature_shards("goal_swap", goal_swap_backbones(config)),
        table_outputs(),
        online_outputs(),
        diagnostic_outputs(),
        report_outputs(),
