# Local runs: `snakemake --cores 2` picks this up through the workflow profile (profiles/default).
cores: 2
printshellcmds: true
rerun-incomplete: true
keep-going: false
latency-wait: 5
default-resources:
  mem_mb: 2000
  runtime: 30
resources:
  mem_mb: 20000
