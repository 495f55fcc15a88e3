groups:
  - name: cl4ad
    rules:
      - alert: Cl4adServerDown
        expr: up{job="cl4ad-server"} == 0
        for: 2m
        labels: {severity: page}
        annotations:
          summary: "cl4ad-server {{ $labels.instance }} is not answering scrapes"
          description: "Workers keep training on their current assignment and buffer summaries, but the curriculum does not move."

      - alert: Cl4adEpisodesRejected
        expr: sum by (curriculum) (rate(cl4ad_episodes_rejected_total[10m])) > 0.01 * sum by (curriculum) (rate(cl4ad_episodes_applied_total[10m]) + rate(cl4ad_episodes_rejected_total[10m]))
        for: 10m
        labels: {severity: ticket}
        annotations:
          summary: "More than 1% of episode summaries for {{ $labels.curriculum }} are rejected"
          description: "A worker sends invalid summaries (NaN, wrong lengths, wrong ids). The server log names the field."

      - alert: Cl4adNoEpisodes
        expr: sum by (curriculum) (rate(cl4ad_episodes_applied_total[30m])) == 0 and on (curriculum) cl4ad_sampling_iteration > 0
        for: 30m
        labels: {severity: ticket}
        annotations:
          summary: "No episodes applied to {{ $labels.curriculum }} for 30 minutes"

      - alert: Cl4adReplayCollapsed
        expr: cl4ad_replay_top10_share > 0.9 and cl4ad_buffer_size > 100
        for: 1h
        labels: {severity: ticket}
        annotations:
          summary: "90% of replay mass of {{ $labels.curriculum }} sits on 10 scenarios"
          description: "Consider a higher temperature or staleness_coef."

      - alert: Cl4adSampleLatencyHigh
        expr: histogram_quantile(0.99, sum by (curriculum, le) (rate(cl4ad_sample_latency_seconds_bucket[10m]))) > 0.005
        for: 15m
        labels: {severity: ticket}
        annotations:
          summary: "p99 SampleScenarios engine time of {{ $labels.curriculum }} above 5 ms"
