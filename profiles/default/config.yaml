# Workflow profile: applied to every run (`snakemake --cores 2` locally, `--profile profiles/slurm` on a
# cluster). Settings here override the same keys of any --profile, so only what holds everywhere lives here:
# machine settings (cores, resource caps, latency) belong to the run's command line or its --profile.
# Every rule declares its own threads and resources (mem_mb, runtime, gpu).
printshellcmds: true
rerun-incomplete: true
