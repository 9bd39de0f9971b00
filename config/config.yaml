# The embedded default: real LIBERO-Goal on the CPU, scripted stochastic experts (no VLA weights needed),
# small sizes. `snakemake --cores 2` runs it end to end; see config/schema.yaml for every key.
suite: libero_goal
tasks: all            # every LIBERO-Goal task that has a scripted expert

sim:
  render_backend: egl
  cameras: [agentview]
  height: 128
  width: 128
  max_steps: 300
  settle_steps: 10

policy:
  name: scripted_expert
  chunk_size: 10
  temperature: 1.0
  waypoint_sigma: 0.01
  action_sigma: 0.05
  perception_sigma: 0.002
  task_temperature: {}   # per-task overrides, e.g. {open_the_middle_drawer_of_the_cabinet: 0.75}

rollouts:
  seed: 0
  blocks: 2
  episodes_per_block: 5
  replan_every: 5
  gamma: 0.99
  mode: sample
