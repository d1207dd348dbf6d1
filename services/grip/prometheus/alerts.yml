# Alert rules for a grip fleet, on the metrics of the HTTP gateway
# (`grip-router --rest`: `GET /metrics`, services/router/src/metrics.rs). The monitoring
# profile's Prometheus evaluates them (MONITORING=1 deploy/fleet up; see
# deploy/README.md); `grip deploy render` copies this file next to its
# prometheus.yml. Their unit tests: alerts.test.yml beside this file
# (`promtool test rules`, run by the grip e2e test `monitoring::`).
groups:
  - name: grip
    rules:
      # The robot is heard (odometry arrives) but no plan for it is: its
      # planner is dead, hung or cut off from it. Planners plan on every
      # odometry sample (10 Hz in the compose fleet).
      - alert: GripRobotNotPlanning
        expr: grip_robot_plan_age_seconds > 5 and grip_robot_odometry_age_seconds < 5
        for: 10s
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.robot }} is not planning"
          description: "The fleet hears {{ $labels.robot }}'s odometry but has had no plan for it for more than 5 s."

      # The planner plans but has stopped the robot (its estimate is too
      # old, or the plan would leave the safe set) for half a minute.
      - alert: GripRobotStopped
        expr: grip_robot_plan_stopped == 1
        for: 30s
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.robot }} is stopped by its planner"
          description: "Every plan for {{ $labels.robot }} in the last 30 s stopped it; its plan status on the live page says why."

      # Nothing of the robot reaches the fleet: cut off, or its plant or
      # on-board router is down. (A cut-off robot keeps driving on its own.)
      - alert: GripRobotUnreachable
        expr: grip_robot_odometry_age_seconds > 10
        for: 10s
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.robot }} is not heard"
          description: "No odometry from {{ $labels.robot }} has reached the fleet router for more than 10 s."

      # A service that answered in the last 10 minutes no longer does.
      # Its series go stale the first scrape it is missing from.
      - alert: GripServiceDown
        expr: max_over_time(grip_uptime_seconds[10m]) unless grip_uptime_seconds
        for: 15s
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.service }} {{ $labels.instance }} is not alive"
          description: "{{ $labels.service }} {{ $labels.instance }} answered health queries in the last 10 minutes and no longer does."

      - alert: GripServiceDegraded
        expr: grip_up == 0
        for: 30s
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.service }} {{ $labels.instance }} reports degraded"
          description: "{{ $labels.service }} {{ $labels.instance }} has reported a degraded status for 30 s; `grip fleet status` shows the reason."

      # Input refused faster than a well-behaved fleet ever sends it: bad
      # messages, contributions the registry turns down, requests without
      # the gateway's token. Any counter named *rejected* or *refused*.
      # rate() drops the metric name, so two such counters of one service
      # would collide: the name is kept as a label first (a subquery, as
      # label_replace takes no range).
      - alert: GripRefusalsRising
        expr: |
          sum by (fleet, service, instance) (
            rate(label_replace({__name__=~"grip_(.+_)?(rejected|refused)(_.+)?_total"}, "counter", "$1", "__name__", "(.+)")[2m:5s])
          ) > 0.05
        for: 2m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.service }} {{ $labels.instance }} refuses input"
          description: "{{ $labels.service }} {{ $labels.instance }} has refused more than 3 inputs a minute for 2 minutes; its rejected.* counters say which."

      # Prometheus cannot read the gateway at all: every alert above is blind.
      - alert: GripGatewayUnreachable
        expr: up{job="grip"} == 0
        for: 15s
        labels:
          severity: critical
        annotations:
          summary: "the HTTP gateway does not answer scrapes"
          description: "Prometheus has not read {{ $labels.instance }}/metrics for 15 s: check the gateway, its uplink to the fleet router, and its token."
