# The roll trials of campaign_plan.yaml alone (README "Running an experiment", step 4)
roll_deg: [10, -20, 30, -35, 25, -10]
stroke_duration: 0.1
rest: 0.2
