$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  vlaprobe workflow configuration. Validated before any job runs (Snakefile and `vlaprobe` CLI);
  defaults below fill missing keys. Names of suites, tasks and policies are checked against LIBERO
  and the policy registry after this schema passes.
type: object
additionalProperties: false
required: [suite, tasks]
properties:
  suite:
    type: string
    description: LIBERO suite name, e.g. libero_goal.
  tasks:
    description: Task names of the suite (as LIBERO spells them), or "all" for every task that has a policy.
    oneOf:
      - type: array
        items: {type: string}
        minItems: 1
        uniqueItems: true
      - type: string
        enum: [all]
  sim:
    type: object
    additionalProperties: false
    default: {}
    properties:
      render_backend:
        type: string
        enum: [egl, osmesa, glfw]
        default: egl
        description: MuJoCo rendering backend (MUJOCO_GL); egl renders headless with Mesa.
      render_quality:
        type: string
        enum: [libero, fast, lowpoly]
        default: libero
        description: "libero: LIBERO's own rendering (what VLA checkpoints were trained on); fast: no reflections, no MSAA (the images differ slightly); lowpoly: fast with the purely visual meshes simplified to 8 mm cells (physics unchanged). Their cost per frame: benchmarks/render_quality.py."
      observation_timing:
        type: string
        enum: [fresh, stale]
        default: fresh
        description: "fresh: images and state computed from the state each step produced; stale: read where robosuite's observables sample them (what LeRobot's and openpi's LIBERO evaluation sees): inside the step's substep loop, body positions and images two 2 ms substeps old, joint positions one. The physics, and the episode's future, is the same under both; the observations differ slightly."
      cameras:
        type: array
        items: {type: string}
        minItems: 1
        uniqueItems: true
        default: [agentview]
        description: Cameras to render; the first is the policy camera (column `image`).
      height: {type: integer, minimum: 16, maximum: 1024, default: 128, description: "Rendered image height (px); VLA checkpoints want what they were trained on (256 for LIBERO)."}
      width: {type: integer, minimum: 16, maximum: 1024, default: 128, description: "Rendered image width (px)."}
      max_steps: {type: integer, minimum: 1, default: 300, description: Episode cap (LIBERO-Goal 300).}
      settle_steps: {type: integer, minimum: 0, default: 10, description: No-op steps after set_init_state.}
  policy:
    type: object
    additionalProperties: false
    default: {}
    properties:
      name: {type: string, default: scripted_expert, description: "Policy registry name: scripted_expert (CPU default), learned (the imitation policy trained in the DAG), pi05 or smolvla (vla extra)."}
      chunk_size: {type: integer, minimum: 1, default: 10, description: "Actions per chunk the scripted expert plans (h of them execute per replan)."}
      temperature: {type: number, minimum: 0, default: 1.0, description: "Scale of all of the policys sampling noise (scripted expert: perception and chunk noise; VLA: the candidates flow-matching noise)."}
      waypoint_sigma: {type: number, minimum: 0, default: 0.01, description: Per-chunk target offset (m) at temperature 1.}
      action_sigma: {type: number, minimum: 0, default: 0.05, description: Per-step arm action noise at temperature 1.}
      perception_sigma: {type: number, minimum: 0, default: 0.002, description: "Object pose error (m) of one observation at temperature 1: a per-episode bias plus a fresh draw at every replan."}
      perception_temperature: {type: number, minimum: 0, description: "Scale of the perception error alone (else the temperature)."}
      perception_bias_share: {type: number, minimum: 0, maximum: 1, default: 0.5, description: "Share of the perception error's variance that is fixed per episode; the rest is re-drawn at every replan (shared by greedy and the K candidates of that replan)."}
      task_temperature:
        type: object
        default: {}
        additionalProperties: {type: number, minimum: 0}
        description: Per-task temperature overrides (task name -> temperature).
      model: {type: string, description: "VLA policies (pi05, smolvla): a local LeRobot checkpoint directory or a model id in the local HF cache."}
      device: {type: string, description: "VLA policies: torch device (cpu, cuda, cuda:1); cuda makes its jobs ask for a GPU."}
      checkpoint: {type: string, description: "Learned policy (CPU only): its trained checkpoint file; default the DAG's results/policies/learned/policy.pt."}
      cameras:
        type: array
        minItems: 1
        items: {type: string}
        description: "VLA policies: env cameras in the order of the policy's image features (default [agentview])."
      tokenizer: {type: string, description: "VLA policies: a local tokenizer directory replacing the checkpoint's."}
      vlm: {type: string, description: "SmolVLA: a local SmolVLM directory replacing the checkpoint's vlm_model_name."}
      num_inference_steps: {type: integer, minimum: 1, description: "VLA policies: flow-matching steps (else the checkpoint's)."}
      revision: {type: string, description: "VLA policies: the model revision in the local HF cache."}
      allow_random_weights: {type: boolean, description: "VLA policies: accept a checkpoint whose weights did not load (tests only)."}
  preflight:
    type: object
    additionalProperties: false
    default: {}
    description: >
      Greedy episodes of a task the paper's policy solves at ceiling, before any rollout, online or diagnostic
      job; a policy below the floor stops the DAG naming what it saw and the known causes.
    properties:
      enabled:
        enum: [auto, true, false]
        default: auto
        description: "auto: for VLA policies only (a scripted expert needs no preflight)."
      task: {type: string, default: put_the_bowl_on_the_stove, description: "The task (the paper's Pi0.5: >= 98% greedy on bowl on the stove)."}
      episodes: {type: integer, minimum: 1, default: 10, description: Greedy episodes.}
      min_success: {type: number, minimum: 0, maximum: 1, default: 0.5, description: Success rate below which the DAG stops.}
      seed: {type: integer, minimum: 0, maximum: 9223372036854775807, default: 0, description: "Base seed of its episodes, derived as rollouts derive theirs from rollouts.seed (equal seeds: preflight episode i is rollout episode i of that task)."}
  learned:
    type: object
    additionalProperties: false
    default: {}
    description: >
      The learned imitation policy the DAG trains (policy `learned`, backbone kind `learned_policy`; their
      `checkpoint` defaults to the DAG's results/policies/learned/policy.pt): the scripted experts'
      demonstrations, the model and its training. Unused unless a policy or backbone reads that checkpoint.
    properties:
      demos:
        type: object
        additionalProperties: false
        default: {}
        properties:
          blocks: {type: integer, minimum: 1, default: 2, description: Demonstration shards (jobs) per task.}
          episodes_per_block: {type: integer, minimum: 1, default: 10, description: "Expert episodes per shard; only successful ones are learned from."}
          temperature: {type: number, minimum: 0, default: 0.3, description: "The scripted experts' temperature (all their noise) while demonstrating."}
          seed: {type: integer, minimum: 0, maximum: 9223372036854775807, default: 7, description: "Base seed of the demonstration episodes (derived as rollout seeds are)."}
      model:
        type: object
        additionalProperties: false
        default: {}
        description: "LearnedPolicyConfig fields: chunk_size, image_layers, width, depth, head_width, head_depth, time_dim, ode_steps, epochs, batch_size, lr, weight_decay, seed (vlaprobe.learned.model)."
        properties:
          chunk_size: {type: integer, minimum: 1, default: 10}
          image_layers: {type: array, minItems: 1, uniqueItems: true, items: {type: string}, default: [head], description: "EfficientNet-Lite0 layers of the agent view it reads (head, blocks.N)."}
          width: {type: integer, minimum: 1, default: 256}
          depth: {type: integer, minimum: 1, default: 3, description: "Trunk layers (the backbone's trunk.0 .. trunk.{depth-1})."}
          head_width: {type: integer, minimum: 1, default: 256}
          head_depth: {type: integer, minimum: 1, default: 3}
          time_dim: {type: integer, minimum: 1, default: 32}
          ode_steps: {type: integer, minimum: 1, default: 10, description: Euler steps from noise to chunk.}
          epochs: {type: integer, minimum: 1, default: 40}
          batch_size: {type: integer, minimum: 1, default: 256}
          lr: {type: number, exclusiveMinimum: 0, default: 0.001}
          weight_decay: {type: number, minimum: 0, default: 0.0001}
          seed: {type: integer, minimum: 0, maximum: 9223372036854775807, default: 0}
      threads: {type: integer, minimum: 1, default: 2, description: Torch threads of the training job (its result depends on them).}
  rollouts:
    type: object
    additionalProperties: false
    default: {}
    properties:
      seed: {type: integer, minimum: 0, maximum: 9223372036854775807, default: 0, description: "Base seed of the rollout episodes (episode seed from it, suite/task and episode index)."}
      blocks: {type: integer, minimum: 1, default: 2, description: Seed blocks (jobs) per task.}
      episodes_per_block: {type: integer, minimum: 1, default: 5, description: "Episodes per rollout shard (one job per suite, task and block)."}
      replan_every: {type: integer, minimum: 1, default: 5, description: Actions executed from each chunk.}
      gamma: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.99, description: "Discount of the Monte-Carlo value target value_mc = gamma**(T-1-t) on success."}
      mode:
        type: string
        enum: [sample, greedy]
        default: sample
        description: Draw each chunk with sample_chunk (mixed outcomes) or use greedy_chunk.
  backbones:
    type: array
    description: >
      Feature extractors; each makes one feature shard per layer per rollout shard. `kind` is a registry
      key (vlaprobe.backbones.BACKBONE_KINDS); other keys are options of that kind.
    default: []
    items:
      type: object
      required: [name, kind]
      properties:
        name: {type: string, pattern: "^[a-z0-9_]+$"}
        kind: {type: string}
        batch_size: {type: integer, minimum: 1, description: Frames per call of this backbone (else features.batch_size).}
        threads: {type: integer, minimum: 1, description: Threads of this backbone's jobs (else its kind's default).}
        mem_mb: {type: integer, minimum: 100, description: "Memory (MB) its jobs ask for (else 3000; 32000 for VLA/VLM kinds)."}
        runtime: {type: integer, minimum: 1, description: "Minutes its jobs ask for (else 30; 120 for VLA/VLM kinds)."}
        device: {type: string, description: "torch device of a model backbone (cpu, cuda, cuda:1, ...)."}
  features:
    type: object
    additionalProperties: false
    default: {}
    properties:
      batch_size: {type: integer, minimum: 1, default: 64, description: Frames per backbone call.}
  goal_swap:
    type: object
    additionalProperties: false
    default: {}
    description: >
      Goal-swap shards: a seeded subset of each rollout shard's frames recomputed under every other
      instruction of the suite (vision-only backbones must not move: the negative control).
    properties:
      frames: {type: integer, minimum: 1, default: 8, description: Frames per rollout shard.}
      seed: {type: integer, minimum: 0, maximum: 9223372036854775807, default: 0, description: "Seed of the frames picked per rollout shard."}
      backbones:
        description: Backbone names that get goal-swap shards, or "all".
        default: all
        oneOf:
          - {type: string, enum: [all]}
          - {type: array, items: {type: string}, uniqueItems: true}
  probes:
    type: object
    additionalProperties: false
    default: {}
    description: Seeded standardized ridge probes, one job per (backbone layer, target, split, seed).
    properties:
      backbones:
        description: Backbone names to probe, or "all".
        default: all
        oneOf:
          - {type: string, enum: [all]}
          - {type: array, items: {type: string}, uniqueItems: true}
      targets:
        type: array
        items: {type: string, enum: [value_mc, success, progress, time_to_go]}
        minItems: 1
        uniqueItems: true
        default: [value_mc]
      splits:
        type: array
        items: {type: string, enum: [demo, task]}
        minItems: 1
        uniqueItems: true
        default: [demo, task]
      seeds: {type: array, items: {type: integer, minimum: 0, maximum: 9223372036854775807}, minItems: 1, uniqueItems: true, default: [0, 1, 2, 3, 4], description: "Probe seeds: each draws its own held-out demo groups."}
      test_fraction: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.2, description: "Share of each tasks demo groups held out (demo split)."}
      cv: {type: integer, minimum: 2, default: 5, description: Grouped CV folds for the ridge penalty.}
      alphas:
        type: array
        items: {type: number, exclusiveMinimum: 0}
        minItems: 1
        uniqueItems: true
        default: [0.01, 0.0316, 0.1, 0.316, 1.0, 3.16, 10.0, 31.6, 100.0, 316.0, 1000.0, 3160.0, 10000.0]
      threads: {type: integer, minimum: 1, default: 1, description: "BLAS threads of one probe job."}
      primary:
        type: object
        additionalProperties: false
        description: >
          The probe the matched-pair table reports first and that online selection uses (backbone and
          layer; target, split and seed default to the first configured ones). Default: the first
          non-oracle backbone of probes.backbones, its last layer.
        default: {}
        properties:
          backbone: {type: string}
          layer: {type: string}
          target: {type: string}
          split: {type: string}
          seed: {type: integer}
  controls:
    type: object
    additionalProperties: false
    default: {}
    properties:
      min_gap: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.2, description: "Label gap of a matched pair (labels lie in [0, 1])."}
      shuffle_seed: {type: integer, minimum: 0, maximum: 9223372036854775807, default: 0, description: "Seed of the label-shuffle controls coin flips."}
      rows:
        type: string
        enum: [test, all]
        default: test
        description: Rows pairs come from, held-out rows of each probe (test) or all its rows.
  online:
    type: object
    additionalProperties: false
    default: {}
    description: >
      Best-of-K test-time selection (paper section 3.4). One job per (family, server, task, strategy);
      random and value-guided runs of one paired unit see the same candidate chunks.
    properties:
      max_steps: {type: integer, minimum: 1, default: 300, description: Episode cap.}
      ceiling: {type: number, minimum: 0, maximum: 1, default: 0.9, description: Greedy rate flagged as a ceiling task.}
      bootstrap: {type: integer, minimum: 100, default: 10000, description: Paired bootstrap resamples.}
      threads: {type: integer, minimum: 1, default: 1, description: Torch threads of a job that scores candidates.}
      branch_workers: {type: integer, minimum: 1, default: 1, description: "Processes that run a value replan's K simulator branches, each with its own env (1: serially in the job's process); results are bit-identical for any number. The job's threads are at least this many; no rerun when it changes."}
      diagnostic:
        type: object
        additionalProperties: false
        default: {}
        description: >
          Rescue branches and the scorer diagnostic per task of the listed families: where greedy fails, the K
          candidates of chosen replans continued by the policy's greedy decode to the end, each branch's end
          observation scored by the online probe (AUC of score vs branch success, top pick vs mean).
        properties:
          families: {type: array, items: {type: string}, uniqueItems: true, default: [], description: Families to diagnose (none by default).}
          states: {type: integer, minimum: 1, default: 4, description: "Official initial states (greedy episodes) per task; with mixed_replans or budget_branches, the most tried."}
          mixed_replans: {type: integer, minimum: 1, description: "Grow each task's sample, state by state, until this many replans with mixed branch outcomes are in (at most `states` states)."}
          budget_branches: {type: integer, minimum: 1, description: "Stop adding states to a task once this many candidate branches have run (each costs a greedy continuation to the episode's end)."}
          points:
            type: array
            minItems: 1
            uniqueItems: true
            default: [phases, 0.25, 0.5, 0.75]
            items: {anyOf: [{const: phases}, {type: number, minimum: 0, maximum: 1}]}
            description: "Replans to branch at: 'phases' (each replan entering a recipe phase) and fractions of the failed episode."
          seed: {type: integer, minimum: 0, maximum: 9223372036854775807, default: 0, description: Episode seeds of the diagnostic (kept apart from the server seeds).}
      probe:
        type: object
        additionalProperties: false
        default: {}
        description: The probe that scores candidates; keys default to probes.primary.
        properties:
          backbone: {type: string}
          layer: {type: string}
          target: {type: string}
          split: {type: string}
          seed: {type: integer}
      families:
        type: array
        default: []
        items:
          type: object
          additionalProperties: false
          required: [name, tasks, servers]
          properties:
            name: {type: string, pattern: "^[a-z0-9_]+$"}
            tasks: {type: array, items: {type: string}, minItems: 1, uniqueItems: true}
            strategies:
              type: array
              items: {type: string, enum: [greedy, random, value, probe_only, reward_only]}
              minItems: 1
              uniqueItems: true
              default: [greedy, random, value]
            episodes_per_server: {type: integer, minimum: 1, default: 1}
            servers:
              type: object
              description: "Server name (letters, digits, _) -> server seed (the paper: 1111/2222/3333); seeds distinct within the family and from other families' unless shared on purpose (shares_servers_with)."
              minProperties: 1
              propertyNames: {pattern: "^[A-Za-z0-9_]+$"}
              additionalProperties: {type: integer, minimum: 0, maximum: 9223372036854775807}
            shares_servers_with:
              type: array
              items: {type: string}
              uniqueItems: true
              default: []
              description: "Families whose server seeds this family reuses on purpose (a K or temperature sweep run on the same units)."
            design:
              type: object
              additionalProperties: false
              default: {}
              description: "The family's declared design, written with its hash before its first online episode (online/{family}/design.json): the primary contrast (a-b, e.g. value-random), one-sided (greater: a above b) or two-sided, the secondary contrasts (Holm-corrected together in Table 3) and the screening that chose its tasks. Contrasts not declared are exploratory. Refused once the family's episodes exist under another design: declare a new family to change it."
              properties:
                primary: {type: string, pattern: "^[a-z_]+-[a-z_]+$", description: "a-b: strategy a against strategy b."}
                alternative: {type: string, enum: [two-sided, greater], default: two-sided}
                secondary: {type: array, items: {type: string, pattern: "^[a-z_]+-[a-z_]+$"}, uniqueItems: true, default: []}
                chosen_by: {type: string, default: "", description: "The screening that chose the family's tasks (a command, a table)."}
            screening:
              type: object
              additionalProperties: false
              default: {}
              description: "Paired greedy and random units of each task, physics only, run before any value episode (the regime measurement of `vlaprobe regime`): the power table (results/tables/online_power) prices the family's planned units with their discordance. units 0: no screening."
              properties:
                units: {type: integer, minimum: 0, default: 0, description: Paired units per task.}
                seed: {type: integer, minimum: 0, maximum: 9223372036854775807, default: 4242, description: "Base seed of its episodes (kept apart from every server seed)."}
            K: {type: integer, minimum: 1, default: 16}
            h: {type: integer, minimum: 1, default: 5}
            temperature: {type: number, minimum: 0, description: "Policy temperature of this family (else the policy temperature)."}
            perception_temperature: {type: number, minimum: 0, description: "Perception-error scale of this family (else the policy's)."}
            task_overrides:
              type: object
              description: "Task -> its own temperature / perception_temperature in this family (per-task regimes)."
              additionalProperties:
                type: object
                additionalProperties: false
                properties:
                  temperature: {type: number, minimum: 0}
                  perception_temperature: {type: number, minimum: 0}
