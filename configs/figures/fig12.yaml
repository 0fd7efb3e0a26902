# Paper Figure 12 (section 4.2.5): Mac-IAICC against MacDec-DDRQN with centralized exploration on Box
# Pushing. The text discusses only Box Pushing for this figure ("the top row"; Overcooked and Warehouse are
# compared with Parallel-MacDec-DDRQN in Figure 13) and does not give the sizes: the panels are the sizes
# with script cells for Mac-IAICC (6-14) and for the value-based rows MacDec-DDRQN is built from (8-30),
# i.e. 8, 10, 12. MacDec-DDRQN has no script (spec 14.1; docs/decisions.md).
# Mac-IPPO and Mac-MAPPO (macro-action PPO, issue 14; not in the paper) run beside Mac-IAICC: presets
# configs/<env>/mac-ippo.yaml and mac-mappo.yaml (docs/decisions.md).
title: "Fig. 12: Mac-IAICC vs MacDec-DDRQN"
seeds: 20
methods:
  - {label: Mac-IAICC, algo: mac-iaicc}
  - {label: Mac-IPPO, algo: mac-ippo}
  - {label: Mac-MAPPO, algo: mac-mappo}
  - {label: MacDec-DDRQN, algo: mac-dec-ddrqn}
rows:
  - - {env: box-pushing-8x8, episodes: 40000, optimal: 259.6915}
    - {env: box-pushing-10x10, episodes: 40000, optimal: 244.1255}
    - {env: box-pushing-12x12, episodes: 40000, optimal: 229.4749}
