# Tiny config for tests: 3 tasks, 2 episodes each, 64x64 images, 2 probe seeds.
suite: libero_goal
tasks: [put_the_bowl_on_the_stove, turn_on_the_stove, put_the_cream_cheese_in_the_bowl]
sim:
  cameras: [agentview]
  height: 64
  width: 64
  max_steps: 95   # cream cheese: one episode succeeds (91 steps), one does not; the probes need both
  settle_steps: 2
  render_quality: lowpoly   # the default config's quality (no reflections, no MSAA, visual meshes simplified)
rollouts:
  seed: 3
  blocks: 1
  episodes_per_block: 2
backbones:
  - {name: efficientnet_lite0, kind: efficientnet_lite0, layers: [blocks.10, head]}
  - {name: proprio, kind: proprio}
  - {name: random_projection, kind: random_projection, dim: 32, seed: 0}
  - {name: minilm, kind: minilm}
  # its parts are the two backbones above: its jobs fuse their shards (config.composite_parts)
  - {name: goal_rp, kind: goal_conditioned, image: {kind: random_projection, dim: 32, seed: 0}}
features:
  batch_size: 8
goal_swap:
  frames: 3
  backbones: [random_projection, goal_rp, minilm]
probes:
  backbones: [proprio, random_projection, goal_rp, efficientnet_lite0]
  seeds: [0, 1]
  cv: 2
  test_fraction: 0.34
  primary: {backbone: goal_rp, layer: features}
controls:
  rows: all   # one held-out episode per task: pairs need all rows here
online:
  max_steps: 30
  bootstrap: 200
  diagnostic: {families: [tiny], states: 1, points: [0.5]}
  families:
    - name: tiny
      tasks: [turn_on_the_stove]
      strategies: [greedy, random, value]
      servers: {s1: 1111, s2: 2222}
      screening: {units: 2, seed: 4242}
      design: {primary: value-random, alternative: greater, secondary: [value-greedy], chosen_by: "the tiny DAG"}
      K: 2
      h: 5
