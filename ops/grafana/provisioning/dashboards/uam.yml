apiVersion: 1
providers:
  - name: uam
    type: file
    options:
      path: /var/lib/grafana/dashboards
