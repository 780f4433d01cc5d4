# An ablation of trust-preserved shared autonomy (Li & Zhang 2024): which part does the work,
# adapting the robots' autonomy to the inferred trust, or the repair messages? Four conditions,
# the 2 x 2 of autonomy (fixed at the trust reported after practice / trust-preserved: follows the
# filter's trust level) and repair (none / the protocol's set, during revolutionary periods),
# played in the orders of a balanced Latin square (4 rows: every condition in every position and
# after every other one equally often). A repair that reveals hidden state (the gas building and
# density: seek confirmation, show critical states, a report naming the gas) is a `gas_revealed`
# game event, so the information a repair gives can be told apart from the autonomy it buys.
# Everything else is the simulation protocol's (li-zhang-2024-sim.yaml): the default study with
# a harder gas leak. Pilot it with
#
#   sartrust simulate --participants 16 --protocol study_protocols/ablation-2x2.yaml --db URL
schema_version: 1
name: ablation-2x2
description: >-
  2 x 2 within-subject ablation: autonomy adaptation (fixed / trust-preserved) x repair
  (none / explanation, seek confirmation, convey uncertainty, show critical states, apology),
  4 trials per condition, orders from a balanced Latin square.

game:
  explosion_time_min: 120.0
  explosion_time_max: 200.0
  gas_replan_density: 0.95
  gas_safety_margin: 3.0

main:
  trials_per_condition: 4
  conditions:
    - id: fixed_none           # = Baseline SA
      strategy: baseline
      label: Team A
    - id: fixed_repair         # fixed autonomy, repair during revolutionary periods
      strategy: fixed_repair
      label: Team B
    - id: adaptive_none        # trust-preserved autonomy, no repair
      strategy: trust_preserved
      label: Team C
      autonomy:
        repair:
          explanation: false
          seek_confirmation: false
          convey_uncertainty: false
          show_critical_states: false
          apology: false
          denial: false
    - id: adaptive_repair      # = Trust-preserved SA
      strategy: trust_preserved
      label: Team D

participants: {}
