# The default SARTrust protocol: the user study of Li & Zhang, "Trust-Preserved Human-Robot
# Shared Autonomy enabled by Bayesian Relational Event Modeling" (IEEE RA-L 2024), with the
# numbers of SPEC §1, §3-§5. Every setting is spelled out here; a protocol of your own needs
# only the lines where it differs (every missing setting takes the value below).
# Reference: docs/study.md. Check a file with:  sartrust serve --protocol FILE  (refused with
# file:line: reason when it is wrong).
schema_version: 1
name: li-zhang-2024
description: >-
  Within-subject comparison of Baseline SA and Trust-preserved SA (6 trials each, order
  counterbalanced) after a free practice phase with robots at autonomy 0.9 and 0.1.

texts:
  title: Search and rescue with robots
  consent: >-
    You are invited to take part in a research study on how people work with robot teammates.
    You will play a short search-and-rescue game several times and answer a few questions; it
    takes about 45 minutes. Your messages to the robots and your answers are recorded under a
    pseudonymous code. You may stop at any time.
  consent_agree: I have read the above and agree to take part.
  instructions: >-
    An earthquake hit the area. With two robots, R1 and R2, you must search every building,
    treat the injured victims (only you can) and have the robots carry them to the shelter, and
    shut down a gas leak before the building explodes. Fire blocks a building's entrance until a
    robot puts it out. Only the robots can sense the gas. Ask a robot what it is doing with
    Status?, or send it to a building with Go!; a robot may refuse an instruction when it
    believes something else is more urgent.

# SPEC §1: the game (app.game.settings.GameSettings; durations in seconds of game time).
game:
  map_size: 100.0            # m, square workspace
  n_buildings: 6
  building_size: 10.0        # m
  building_gap: 5.0          # m, at least, between buildings
  fires_min: 2
  fires_max: 3
  injured_min: 3             # in total
  injured_max: 6
  uninjured_min: 0
  uninjured_max: 4
  max_victims_per_building: 3
  human_speed: 5.0           # m/s
  robot_speed: 7.0
  robot_carry_speed: 4.0
  extinguish_duration: 8.0
  search_duration: 5.0
  treat_duration: 8.0
  shut_gas_duration: 6.0
  reply_delay: 1.0
  resend_window: 15.0        # seek confirmation: a resend within this is obeyed (SPEC §4)
  explosion_time_min: 150.0
  explosion_time_max: 240.0
  gas_replan_density: 0.5
  gas_safety_margin: 20.0
  tick_rate: 10              # Hz
  time_limit: 300.0
  # The robots' sentences (app.game.texts.Wording: str.format templates, docs/engine.md
  # "Wording"); any left out keep the SPEC's words. For example:
  # wording:
  #   comply: "Sure, I am going there."
  #   refuse: "Sorry, but I have to prioritize going to {place}."

# SPEC §3: the trust model, online filter and grounding.
trust:
  window: 10.0               # T, s
  memory: 30.0               # W, s
  drift: 0.02                # eps; 0 = the paper's plain sequential Bayes
  prior: reported            # pi_0 centred on the trust reported after practice (or: uniform)
  prior_sd: 0.15
  risk: mean                 # mean | meanvar:beta | var:a | cvar:a
  carry_over: true           # the filter carries over between the trials of a condition
  # The grounding fallback and the ridge's centre, from synthetic participants' practice (see
  # theta_pop_source and docs/study.md, "theta_pop"); replace it with your pilot's fit.
  theta_pop:
    baseline_inquire: -4.52
    baseline_instruct: -3.241
    inertia: -0.038
    reciprocity: -0.118
    command: 0.063
    trust: -0.326
  theta_pop_source: >-
    sartrust fit (maximum likelihood) on the practice of 20 synthetic participants
    (app.participants, default settings: 30 practice trials, 319 commands), robots at 0.9/0.1,
    with the trust each reported on the survey after practice: python -m app.study.theta_pop
    --participants 20 --seed 1 (values rounded to 3 decimals)
  ridge_tau: 1.0             # grounding is a MAP fit centred on theta_pop (null: maximum likelihood)
  max_se: 5.0                # a practice fit with a larger standard error is not used
  min_commands: 5            # fewer practice commands: no fit, theta_pop
  # Extensions of the paper's model (docs/model.md §9); these values are the paper's.
  effects: shared            # shared | type_specific (trust_inquire, trust_instruct)
  statistics: []             # extra statistics: recency, refusal
  drift_model: uniform       # uniform | mixture (slow drift of sd drift_sd + sudden change eps)
  drift_sd: 0.05
  probe_observation: false   # the trust probe after a trial re-anchors the carried posterior
  probe_sd: 0.15             # noise sd of a probe answer (0-10 / 10)

# SPEC §4: shared autonomy.
autonomy:
  autonomy_min: 0.1          # L_autonomy = clip(L_trust, 0.1, 0.9)
  autonomy_max: 0.9
  pem_threshold: -0.01       # per second: D_k below it is an inflection
  initial_windows: 3         # revolutionary at the start of a robot's first trial
  extension_windows: 3       # revolutionary after the last inflection
  repair:                    # each strategy of the paper's Table I, switchable
    explanation: true        # "My priority has been adjusted due to ..."
    seek_confirmation: true  # "... Please resend your decision." (game.resend_window)
    convey_uncertainty: true # confidence with each report
    show_critical_states: true  # the gas building and density on the participant's map
    apology: true            # after a robot's choice went wrong
    denial: false            # the alternative to apology; apology wins when both are on
  reveal:                    # what a repair may tell of the hidden gas leak, and when
    startup: true            # the start-up windows' repairs may show it (show critical states,
                             # seek confirmation); false: only after a detected drop in trust

# SPEC §5: the procedure.
practice:
  autonomies: [0.9, 0.1]     # one robot high, one low
  randomise_robots: true     # which robot gets which, per participant
  min_trials: 1
  max_trials: 5              # the participant chooses when to stop within these

main:
  conditions:                # order counterbalanced (balanced Latin square) over completers
    - id: baseline
      strategy: baseline
      label: Team A
    - id: trust_preserved
      strategy: trust_preserved
      label: Team B
  trials_per_condition: 6
  scenario_seeds: null       # null: 6 scenarios drawn per participant, met in both conditions
  dropout_after_minutes: 60.0 # no move this long: the participation ends (outcome timed_out)
  label_order: counterbalanced  # the labels rotated over the conditions per participant
                             # (crossed with the order; no label stands for a condition) | fixed

surveys:
  trust:                     # after practice, once per robot
    text: To what degree do you accept {robot}'s decisions?
    low: 0 - Not at all
    high: 10 - Completely
    min: 0
    max: 10
  fluency:                   # after each condition (Hoffman 2019, tailored), all required
    - id: easy
      text: It was easy to complete the tasks with this team.
      low: 0 - Not at all agree
      high: 10 - Totally agree
    - id: helpful
      text: The robots were helpful in completing the tasks.
      low: 0 - Not at all agree
      high: 10 - Totally agree
    - id: trust
      text: I trusted the robots' awareness of the situation.
      low: 0 - Not at all agree
      high: 10 - Totally agree
    - id: member
      text: The robots acted like members of the team.
      low: 0 - Not at all agree
      high: 10 - Totally agree
    - id: improve
      text: The robots' responses helped improve my trust in them.
      low: 0 - Not at all agree
      high: 10 - Totally agree
  preference_text: Which team would you rather work with in the future?

# Optional blocks (SPEC §5), off as in the paper.
demographics:
  enabled: false
trust_probe:                 # after every main-phase trial, per robot: the filter's ground truth
  enabled: false
nasa_tlx:                    # raw TLX after each condition
  enabled: false
attention_checks:
  enabled: false
  max_failures: 0
  on_exclusion: flag         # flag | end

completion:
  code: null                 # null: a code per participant; or one code (Prolific style)
  redirect_url: null         # e.g. https://app.prolific.com/submissions/complete?cc={code}

# How a participation ends: each outcome's code and/or redirect, and the action its code has on
# the recruitment site (approve | screen_out | return | review: what the participant is told).
# On Prolific, add one completion code per outcome you use, with the same action. null code:
# none (completed: completion.code, else one per participant); null redirect: none
# (completed: completion.redirect_url). `text:` replaces the words the participant reads.
outcomes:
  completed: {code: null, redirect_url: null, action: approve}
  failed_attention: {code: null, redirect_url: null, action: review}  # attention rule: end
  timed_out: {code: null, redirect_url: null, action: return}  # no move for dropout_after_minutes
  withdrawn: {code: null, redirect_url: null, action: return}  # the withdraw link
  screened_out: {code: null, redirect_url: null, action: screen_out}  # before consent
  study_full: {code: null, redirect_url: null, action: return}  # target of completers reached

# The analysis plan, declared before data collection (`sartrust protocol plan FILE` writes the
# pre-registration from it). `sartrust analyze` marks these tests confirmatory, every other
# result exploratory, and corrects p-values within each family (docs/data.md).
analysis:
  primary:                   # measure: success_rate | duration | commands | commands_per_minute
    - measure: success_rate  #   | a fluency or tlx_<id> item | preference
      test: gee              # gee | paired_t | two_sample_t | wilcoxon | binomial
      hypothesis: >-
        Teams succeed in more games with trust-preserved than with baseline shared autonomy.
    - measure: duration
      test: paired_t
      hypothesis: Successful games are shorter with trust-preserved shared autonomy.
    - measure: commands_per_minute
      test: paired_t
      hypothesis: >-
        Participants send fewer commands per minute with trust-preserved shared autonomy.
  correction: holm           # holm | bonferroni | sidak | holm-sidak | simes-hochberg | hommel
  alpha: 0.05                #   | fdr_bh | fdr_by | none (within each family)
  sample_size: null          # planned completers
  sample_size_rationale: ""
  stopping_rule: ""
  exploratory: >-
    Every other test in the report (the other objective measures, the questionnaire items, the
    preference, period, game and order effects) is exploratory.

# Time limits (minutes; null: none), enforced by the server: past one the participation ends
# with outcome timed_out. Pages show the time left. Games have game.time_limit of their own.
time_limits:
  session_minutes: null      # the whole participation, from consent
  pages:                     # one page of each kind
    instructions: null
    practice: null           # the practice page between games
    condition: null          # a team's introduction
    survey: null             # every questionnaire page

# Who may take part, checked before the consent page (a visitor who fails a rule sees its page
# with the screened_out outcome; counted in visitor_outcomes with the rule, nothing else kept).
admission:
  keyboard: true             # a mouse or trackpad (so a keyboard): touch-only devices refused
  min_viewport: {width: 1024, height: 600}  # window inner size, CSS px; null: any
  browsers: null             # e.g. [chrome, firefox, safari, edge] (ua-parser families)
  max_rtt_ms: null           # largest median round trip the check page measures; null: any
  rtt_samples: 5
  exclude_studies: []        # earlier studies whose participants (PROLIFIC_PID) are refused

# A game whose participant stays disconnected (tab closed, network lost, window too small):
# after grace_seconds (null: live.pause_limit) the action: invalid (the participant moves on)
# | robots (the robots finish it at full autonomy) | failure (it ends, failed) | end (the
# participation ends with `outcome`: timed_out | failed_attention).
on_disconnect:
  practice: {grace_seconds: null, action: invalid, outcome: timed_out}
  main: {grace_seconds: null, action: invalid, outcome: timed_out}

# The live server (app.live.settings.LiveSettings; flags of `sartrust serve` override these).
live:
  pause_limit: 120.0         # s disconnected before a trial is marked invalid
  restart_policy: resume     # after a server restart: resume (replay) | replace
  demo_enabled: true         # /play?seed=N outside the study
  demo_max_trials: 20        # /play trials at once

# What anonymous visitors of the study link can make the server do.
limits:
  max_live_trials: 200       # study trials at once; a participant beyond it waits ("full")
  max_entries_per_minute: 120

# The withdraw link on every study page (texts: withdrawal.confirm, withdrawal.goodbye).
withdrawal:
  data: keep                 # keep (flagged withdrawn) | delete (answers, game logs, ids erased)
