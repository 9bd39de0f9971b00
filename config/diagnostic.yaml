# The scorer diagnostic at a size that can answer: layered over a config, never used alone.
#
#   snakemake --cores 2 --configfile config/config.yaml config/diagnostic.yaml
#
# Each task of the diagnosed families adds official states one at a time until 50 replans with mixed branch
# outcomes are in (three tasks that reach it pool 150), at most 80 states, and stops a task that has run 2500
# candidate branches (a task whose failures no candidate rescues would otherwise run all 80). The table's
# stopped_by column says which ended each task. Everything else is the config's own: only the rescue-branch,
# scoring and table jobs rerun. The budget bounds each task's time: its branch job logs its progress after
# every state, and results/benchmarks/online/rescue holds its cost. Finished states are journaled, and the
# growth keys are not part of the journal's identity: a killed or interrupted branch job resumes from its
# journal, even with raised growth keys. A finished job's journal is removed with its outputs written, so
# growing a finished diagnostic reruns its states.
online:
  diagnostic:
    states: 80
    mixed_replans: 50
    budget_branches: 2500
