# Paper Figure 10 (section 4.2.3): the four macro-action actor-critic methods. Top row: two Box Pushing
# sizes, then Overcooked A and B; bottom row: Warehouse A-E (paper labels; script labels A, C, D, E, B).
# The text says "the left two at the top row" are Box Pushing, the smaller one where Naive Mac-IACC nearly
# matches Mac-IAICC and a larger one where it falls behind, without the sizes: the panels are the smallest
# and the largest size with script cells for all four methods (6x6, 14x14). Box Pushing critics are the
# state critics (MacIAISC / NaiveMacIASC, spec 12.9); the other domains use joint-history critics.
# Warehouse-B runs the spec's OSD-T-v0 env (2 mobile robots) for every method, although the script cells of
# Mac-IAICC and Naive Mac-IACC ran OSD-T-v1 (configs/warehouse-b-3robots/ has those; warehouse.md 14.3, 15).
# Budgets are the cells' episode counts.
# Mac-IPPO and Mac-MAPPO (macro-action PPO, issue 14; not in the paper) run beside Mac-IAICC: presets
# configs/<env>/mac-ippo.yaml and mac-mappo.yaml (docs/decisions.md).
title: "Fig. 10: macro-action asynchronous actor-critic methods"
seeds: 20
methods:
  - {label: Mac-IAC, algo: mac-iac}
  - {label: Mac-CAC, algo: mac-cac}
  - {label: Naive Mac-IACC, algo: naive-mac-iacc}
  - {label: Mac-IAICC, algo: mac-iaicc}
  - {label: Mac-IPPO, algo: mac-ippo}
  - {label: Mac-MAPPO, algo: mac-mappo}
rows:
  - - {env: box-pushing-6x6, episodes: 40000, optimal: 270.6055}
    - {env: box-pushing-14x14, episodes: 40000, optimal: 215.6859}
    - {env: overcooked-a, episodes: 100000, best_known: 180.4713}
    - {env: overcooked-b, episodes: 120000, best_known: 160.5525}
  - - {env: warehouse-a, episodes: 40000, optimal: 533}
    - {env: warehouse-b, episodes: 80000, optimal: 803}
    - {env: warehouse-c, episodes: 80000, optimal: 803}
    - {env: warehouse-d, episodes: 100000, optimal: 1053}
    - {env: warehouse-e, episodes: 40000, optimal: 533}
