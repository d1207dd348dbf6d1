# Unit tests of alerts.yml: `promtool test rules alerts.test.yml`.
# Series notation: 'a+bxN' is a, a+b, ... (N + 1 samples, one per interval).
rule_files: [alerts.yml]
evaluation_interval: 5s
tests:
  # robot-1's planner dies at 35 s; robot-2 keeps planning; robot-3 is cut off.
  - interval: 5s
    input_series:
      - series: 'grip_robot_plan_age_seconds{fleet="demo",robot="robot-1"}'
        values: '0.1+0x6 1+5x12'
      - series: 'grip_robot_odometry_age_seconds{fleet="demo",robot="robot-1"}'
        values: '0.1+0x19'
      - series: 'grip_robot_plan_age_seconds{fleet="demo",robot="robot-2"}'
        values: '0.1+0x19'
      - series: 'grip_robot_odometry_age_seconds{fleet="demo",robot="robot-2"}'
        values: '0.1+0x19'
      - series: 'grip_robot_plan_age_seconds{fleet="demo",robot="robot-3"}'
        values: '0.1+0x6 1+5x12'
      - series: 'grip_robot_odometry_age_seconds{fleet="demo",robot="robot-3"}'
        values: '0.1+0x6 1+5x12'
    alert_rule_test:
      - eval_time: 30s
        alertname: GripRobotNotPlanning
        exp_alerts: []
      # Over 5 s from 40 s on, for 10 s: pending at 45 s, firing by 50 s.
      - eval_time: 45s
        alertname: GripRobotNotPlanning
        exp_alerts: []
      - eval_time: 60s
        alertname: GripRobotNotPlanning
        exp_alerts:
          - exp_labels: {severity: critical, fleet: demo, robot: robot-1}
            exp_annotations:
              summary: "robot-1 is not planning"
              description: "The fleet hears robot-1's odometry but has had no plan for it for more than 5 s."
      # robot-3 is not heard at all: unreachable, not "not planning".
      - eval_time: 90s
        alertname: GripRobotUnreachable
        exp_alerts:
          - exp_labels: {severity: warning, fleet: demo, robot: robot-3}
            exp_annotations:
              summary: "robot-3 is not heard"
              description: "No odometry from robot-3 has reached the fleet router for more than 10 s."

  # The estimator of robot-1 vanishes from the scrape at 30 s (stale);
  # the registry stays.
  - interval: 5s
    input_series:
      - series: 'grip_uptime_seconds{fleet="demo",service="estimator",instance="robot-1",robot="robot-1"}'
        values: '1+5x5 stale'
      - series: 'grip_uptime_seconds{fleet="demo",service="registry",instance="registry"}'
        values: '1+5x20'
      - series: 'grip_up{fleet="demo",service="registry",instance="registry"}'
        values: '1x20'
    alert_rule_test:
      - eval_time: 25s
        alertname: GripServiceDown
        exp_alerts: []
      - eval_time: 55s
        alertname: GripServiceDown
        exp_alerts:
          - exp_labels: {severity: critical, fleet: demo, service: estimator, instance: robot-1, robot: robot-1}
            exp_annotations:
              summary: "estimator robot-1 is not alive"
              description: "estimator robot-1 answered health queries in the last 10 minutes and no longer does."
      - eval_time: 100s
        alertname: GripServiceDegraded
        exp_alerts: []

  # The registry refuses two contributions a second (of two kinds); the
  # planner's bad JSON stays at a steady count.
  - interval: 15s
    input_series:
      - series: 'grip_contributions_rejected_drift_total{fleet="demo",service="registry",instance="registry"}'
        values: '0+30x40'
      - series: 'grip_rejected_bad_json_total{fleet="demo",service="planner",instance="robot-2",robot="robot-2"}'
        values: '3+0x40'
      # Two refusal counters of one service: summed, not a collision.
      - series: 'grip_contributions_rejected_stale_total{fleet="demo",service="registry",instance="registry"}'
        values: '0+1x40'
      - series: 'up{job="grip",instance="gateway:8000"}'
        values: '1x20 0x20'
    alert_rule_test:
      - eval_time: 1m
        alertname: GripRefusalsRising
        exp_alerts: []
      - eval_time: 5m
        alertname: GripRefusalsRising
        exp_alerts:
          - exp_labels: {severity: warning, fleet: demo, service: registry, instance: registry}
            exp_annotations:
              summary: "registry registry refuses input"
              description: "registry registry has refused more than 3 inputs a minute for 2 minutes; its rejected.* counters say which."
      - eval_time: 4m
        alertname: GripGatewayUnreachable
        exp_alerts: []
      - eval_time: 6m
        alertname: GripGatewayUnreachable
        exp_alerts:
          - exp_labels: {severity: critical, job: grip, instance: "gateway:8000"}
            exp_annotations:
              summary: "the HTTP gateway does not answer scrapes"
              description: "Prometheus has not read gateway:8000/metrics for 15 s: check the gateway, its uplink to the fleet router, and its token."
