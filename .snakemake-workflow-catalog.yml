# How the Snakemake workflow catalog (and snakedeploy) presents and deploys this workflow.
usage:
  mandatory-flags:
    desc: >
      None for the CPU default (config/config.yaml; `pip install -e .` first: the rules call the vlaprobe
      package). Another config: --configfile FILE (keys: config/README.md). A cluster: --profile profiles/slurm.
    flags: ""
  software-stack-deployment:
    conda: true
    apptainer: false
    apptainer+conda: false
  report: true
