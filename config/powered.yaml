# Online selection powered for a 15-point effect: layered over a config, never used alone.
#
#   snakemake --cores 2 --configfile config/config.yaml config/powered.yaml
#
# The default run's power table (docs/results/default, the pooled hard3 row) gives the discordance of greedy
# and random, about 0.38. Taking it for value against random, the two-sided exact McNemar test needs about
# 140 paired units for 80% power at 15 points (`vlaprobe.stats.mcnemar_power`); the default family's 18 reach
# no effect at 80%. This family runs 150 (50 per task) with greedy, random, value and reward_only on the
# hard-3 tasks at the default's temperatures, its two-sided design declared before its first episode.
# Layered over a finished default run, only its screening, design and online jobs, the online tables and
# plots, and the summary run. The family replaces the config's families (YAML lists are not merged), and the
# scorer diagnostic is off: it diagnoses hard3, which this run does not have.
online:
  diagnostic:
    families: []
  families:
    - name: hard3_powered
      tasks: [open_the_middle_drawer_of_the_cabinet, push_the_plate_to_the_front_of_the_stove,
              put_the_wine_bottle_on_the_rack]
      strategies: [greedy, random, value, reward_only]
      episodes_per_server: 10
      servers: {p1: 51111, p2: 52222, p3: 53333, p4: 54444, p5: 55555}
      screening: {units: 20, seed: 54242}
      design:
        primary: value-random
        secondary: [value-greedy, reward_only-random]
        chosen_by: "80% power at 15 points at the default run's pooled hard3 discordance (about 140 units)"
      K: 8
      h: 5
      task_overrides:
        open_the_middle_drawer_of_the_cabinet: {temperature: 1.25}
        push_the_plate_to_the_front_of_the_stove: {temperature: 1.5}
        put_the_wine_bottle_on_the_rack: {temperature: 3.0}
