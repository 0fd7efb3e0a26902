# Paper Figure 13 (section 4.2.5): Mac-IAICC against Parallel-MacDec-DDRQN. Top row Overcooked A and B;
# then "two warehouse scenarios", not named in the text. Parallel-MacDec-DDRQN is built from value-based
# rows, which exist for paper Warehouse-A, -B and -E only (script labels A, C, B): the panels are A, the
# base scenario, and B, the larger three-human one with horizon 250 (E is A's map with other human speeds).
# Warehouse-B runs the spec's OSD-T-v0 env (2 mobile robots), although the Mac-IAICC script cell ran
# OSD-T-v1 (configs/warehouse-b-3robots/mac-iaicc.yaml). Parallel-MacDec-DDRQN has no script (spec 14.1).
# Budgets: Overcooked B takes the Mac-IAICC cell's 120k episodes (the value-based rows train 100k).
# Mac-IPPO and Mac-MAPPO (macro-action PPO, issue 14; not in the paper) run beside Mac-IAICC: presets
# configs/<env>/mac-ippo.yaml and mac-mappo.yaml (docs/decisions.md).
title: "Fig. 13: Mac-IAICC vs Parallel-MacDec-DDRQN"
seeds: 20
methods:
  - {label: Mac-IAICC, algo: mac-iaicc}
  - {label: Mac-IPPO, algo: mac-ippo}
  - {label: Mac-MAPPO, algo: mac-mappo}
  - {label: Parallel-MacDec-DDRQN, algo: parallel-mac-dec-ddrqn}
rows:
  - - {env: overcooked-a, episodes: 100000, best_known: 180.4713}
    - {env: overcooked-b, episodes: 120000, best_known: 160.5525}
  - - {env: warehouse-a, episodes: 40000, optimal: 533}
    - {env: warehouse-b, episodes: 80000, optimal: 803}
