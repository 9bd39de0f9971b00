# Tiny config for tests: 2 tasks, 2 episodes, short horizon, 64x64 images.
suite: libero_goal
tasks: [put_the_bowl_on_the_stove, open_the_middle_drawer_of_the_cabinet]
sim:
  cameras: [agentview]
  height: 64
  width: 64
  max_steps: 12
  settle_steps: 2
rollouts:
  seed: 3
  blocks: 1
  episodes_per_block: 2
backbones:
  - {name: efficientnet_lite0, kind: efficientnet_lite0, layers: [head]}
  - {name: proprio, kind: proprio}
  - {name: random_projection, kind: random_projection, dim: 32, seed: 0}
  - {name: goal_rp, kind: goal_conditioned, image: {kind: random_projection, dim: 16}}
features:
  batch_size: 8
goal_swap:
  frames: 3
  backbones: [random_projection, goal_rp]
