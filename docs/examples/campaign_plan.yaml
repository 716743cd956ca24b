# A campaign plan (README "Running an experiment"): rollflap campaign docs/examples/campaign_plan.yaml --out camp
roll_deg: [10, -20, 30, -35, 25, -10]          # through the planner
strokes:                                       # open loop, built by the model (the paper's Fig. 7 on a rig)
  - {sweep_right_deg: 60, sweep_left_deg: 100, peak_right: 0.4, peak_left: 0.6}
  - {sweep_right_deg: 120, sweep_left_deg: 80, peak_right: 0.7, peak_left: 0.3}
  - {sweep_right_deg: 40, sweep_left_deg: 130, peak_right: 0.5, peak_left: 0.5}
  - {sweep_right_deg: 140, sweep_left_deg: 70, peak_right: 0.3, peak_left: 0.6}
repeats: 2
stroke_duration: 0.1
rest: 0.2
