# Workflow profile: applied to every run (`snakemake --cores 2` locally, `--profile profiles/slurm` on a
# cluster). Settings here override the same keys of any --profile, so only what holds everywhere lives here:
# machine settings (cores, resource caps, latency) belong to the run's command line or its --profile.
# Every rule declares its own threads and resources (mem_mb, runtime, gpu).
printshellcmds: true
rerun-incomplete: true
# Snakemake's default rate limit (100 jobs a second) re-runs job selection every second, statting every ready
# job's inputs each time: a quarter of a core of the default run's 2 went to it. Selection on each finished
# job, and every 10 s, is all a DAG of minutes-long jobs needs; the greedy selector is the cheap one and
# follows the rules' priorities. The timespan is also how long every snakemake process waits at its exit (its
# re-selection timer is a non-daemon thread): at 1m each run, and each cluster job's own snakemake, ended a
# minute late.
max-jobs-per-timespan: 1000/10s
scheduler: greedy
