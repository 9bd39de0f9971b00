# The paper's setup (seed paper, sections 3-4 and the appendix): LIBERO-Goal, 1,400 Pi0.5 trajectories,
# every Table 1 feature family that vlaprobe has an adapter for, five probe seeds, the Pi0.5
# vlm_final_output value probe as the online selector, K=16, h=5, and the three run families with their
# three servers and fixed seeds. The same DAG as config/config.yaml, on GPUs:
#
#   pip install -e '.[vla,slurm]'                  # Python >= 3.12 (docs: VLAs and the paper config)
#   snakemake -n --configfile config/paper.yaml    # the full plan; builds on any machine
#   snakemake --profile profiles/slurm --configfile config/paper.yaml
#
# Every model is read from local files only: download them once on a machine with hub access
# (`hf download <id> --local-dir <dir>`) and point `model:` at the directories (or fill HF_HOME's cache
# with the ids below). Pi0.5 also needs its PaliGemma tokenizer (google/paligemma-3b-pt-224) in the cache or
# as `tokenizer:`, SmolVLA its SmolVLM2 config/processor (HuggingFaceTB/SmolVLM2-500M-Video-Instruct) as `vlm:`.
suite: libero_goal
tasks: all

sim:
  render_backend: egl
  render_quality: libero   # LIBERO's own rendering: what the VLA checkpoints were trained on
  # LeRobot's lerobot-eval (where pi05_libero_finetuned scores 98% on LIBERO-Goal) and openpi's client read
  # robosuite's observations as robosuite returns them: one physics substep stale.
  observation_timing: stale
  # LeRobot's LIBERO convention for Pi0.5: the agent view and the wrist camera, 256x256 (the policy resizes
  # with padding to 224x224).
  cameras: [agentview, robot0_eye_in_hand]
  height: 256
  width: 256
  max_steps: 300
  settle_steps: 10

# The Pi0.5 LIBERO checkpoint LeRobot documents as fine-tuned on LIBERO (`lerobot/pi05_libero_finetuned`;
# `lerobot/pi05_libero_base` is the pre-fine-tuning base, reported at 0% under lerobot-eval). Pin `revision:`
# to the snapshot you downloaded (hf download lerobot/pi05_libero_finetuned) so a later upload cannot change it.
policy:
  name: pi05
  model: lerobot/pi05_libero_finetuned
  device: cuda
  cameras: [agentview, robot0_eye_in_hand]
  temperature: 1.0     # scale of the sampled candidates' flow-matching noise; greedy keeps 1

# 1,400 trajectories: 10 tasks x 14 seed blocks x 10 episodes, sampled chunks (mixed outcomes), replanning
# every 5 actions as the online selector does.
rollouts:
  seed: 0
  blocks: 14
  episodes_per_block: 10
  replan_every: 5
  gamma: 0.99
  mode: sample

# Table 1 families with adapters (Pi0 and OpenVLA-v0.1 have none here: Pi0 is a different LeRobot class, and
# OpenVLA-v0.1's checkpoint code predates the transformers this environment runs).
backbones:
  - name: pi05
    kind: pi05
    model: lerobot/pi05_libero_finetuned   # the policy's checkpoint: features of the policy that acts
    cameras: [agentview, robot0_eye_in_hand]
    layers: [vision, vlm.8, vlm_final]
    device: cuda
    batch_size: 32
  - name: smolvla
    kind: smolvla
    model: HuggingFaceVLA/smolvla_libero
    vlm: /models/SmolVLM2-500M-Video-Instruct
    cameras: [agentview, robot0_eye_in_hand]
    layers: [vision, vlm.15, vlm_final]
    device: cuda
    batch_size: 32
  - name: openvla
    kind: openvla
    model: /models/openvla-7b-finetuned-libero-goal
    trust_remote_code: true  # OpenVLA's modelling code ships in the checkpoint (config.json auto_map)
    layers: [vision, llm.7, llm.20, llm_final]
    dtype: bfloat16
    device: cuda
    batch_size: 16
  - name: openvla_oft
    kind: openvla
    model: /models/openvla-7b-oft-finetuned-libero-goal
    trust_remote_code: true
    layers: [vision, llm.7, llm.20, llm_final]
    dtype: bfloat16
    device: cuda
    batch_size: 16
  - {name: dinov2, kind: dinov2, model: facebook/dinov2-base, layers: [hidden.6, last], device: cuda}
  - {name: clip, kind: clip_vision, model: openai/clip-vit-base-patch16, layers: [hidden.6, pooled], device: cuda}
  - {name: proprio, kind: proprio}
  - {name: random_projection, kind: random_projection, dim: 512, seed: 0}
  - {name: progress, kind: progress}
  - {name: time_to_go, kind: time_to_go}
  - {name: task_onehot, kind: task_onehot}

features:
  batch_size: 32

# Goal swaps (Table 5 of the appendix): the vision-only control and Pi0.5's VLM layers.
goal_swap:
  frames: 8
  seed: 0
  backbones: [pi05]

probes:
  seeds: [0, 1, 2, 3, 4]
  splits: [demo, task]
  targets: [value_mc]
  # The selector of the online runs: the Pi0.5 vlm_final_output value probe.
  primary: {backbone: pi05, layer: vlm_final, target: value_mc, split: demo, seed: 0}

controls:
  min_gap: 0.2
  rows: test

# Paper Table 3: hard-3 on servers 1111-3333, the push-plate follow-up on 4444-6666, the wine-rack follow-up
# on 7777-9999; 50 episodes per server, task and strategy (150 per task and family, 300 merged per task).
# The appendix's K sweep (K = 8, 32) and temperature sweep are families of the same DAG; their server seeds
# are vlaprobe's choice (the paper does not give them).
online:
  max_steps: 300
  families:
    - name: hard3
      tasks: [push_the_plate_to_the_front_of_the_stove, put_the_wine_bottle_on_the_rack,
              open_the_middle_drawer_of_the_cabinet]
      strategies: [greedy, random, value]
      episodes_per_server: 50
      servers: {s1: 1111, s2: 2222, s3: 3333}
      # Paired greedy/random units per task before any value episode: what 150 units per task can detect.
      screening: {units: 50, seed: 4242}
      K: 16
      h: 5
    - name: push_plate_followup
      tasks: [push_the_plate_to_the_front_of_the_stove]
      strategies: [greedy, random, value]
      episodes_per_server: 50
      servers: {s1: 4444, s2: 5555, s3: 6666}
      K: 16
      h: 5
    - name: wine_rack_followup
      tasks: [put_the_wine_bottle_on_the_rack]
      strategies: [greedy, random, value]
      episodes_per_server: 50
      servers: {s1: 7777, s2: 8888, s3: 9999}
      K: 16
      h: 5
    - name: k8
      tasks: [push_the_plate_to_the_front_of_the_stove, put_the_wine_bottle_on_the_rack]
      strategies: [random, value]
      episodes_per_server: 50
      servers: {s1: 10101}
      K: 8
      h: 5
    - name: k32
      tasks: [push_the_plate_to_the_front_of_the_stove, put_the_wine_bottle_on_the_rack]
      strategies: [random, value]
      episodes_per_server: 50
      servers: {s1: 10101}
      shares_servers_with: [k8]  # the K sweep runs both K on the same units
      K: 32
      h: 5
    - name: temp03
      tasks: [open_the_middle_drawer_of_the_cabinet, open_the_top_drawer_and_put_the_bowl_inside]
      strategies: [random, value]
      episodes_per_server: 20
      servers: {s1: 20202}
      K: 16
      h: 5
      temperature: 0.3
    - name: temp07
      tasks: [open_the_middle_drawer_of_the_cabinet, open_the_top_drawer_and_put_the_bowl_inside]
      strategies: [random, value]
      episodes_per_server: 20
      servers: {s1: 20202}
      shares_servers_with: [temp03]  # the temperature sweep runs both temperatures on the same units
      K: 16
      h: 5
      temperature: 0.7
