# The default study (li-zhang-2024.yaml) made hard enough for its effects to show with synthetic
# participants: the robots leave the gas leak later (at 95% density, or 3 s before they could no
# longer shut it), and the leak is faster (explosion after 120-200 s), so an obeyed instruction
# that sends a robot away from the leak at the wrong moment can cost the trial. Under these
# settings the synthetic participants of docs/participants.md succeed in 70-85% of Baseline SA
# trials (docs/participants.md, "Difficulty"). Every other setting is the default protocol's.
#
#   sartrust simulate --participants 16 --seed 1 --db sqlite:///sim.sqlite
#
# uses this file unless --protocol names another.
schema_version: 1
name: li-zhang-2024-sim
description: >-
  The default protocol (Baseline SA vs Trust-preserved SA, 6 trials each, counterbalanced)
  with a harder gas leak, for simulated pilots.

game:
  explosion_time_min: 120.0
  explosion_time_max: 200.0
  gas_replan_density: 0.95   # robots go for the leak at this density ...
  gas_safety_margin: 3.0     # ... or when it would explode 3 s after they could shut it

# The synthetic participants (docs/participants.md); all defaults.
participants: {}
