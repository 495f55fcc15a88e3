# cl4ad curriculum server: one replica (curricula are held in memory and
# snapshotted to the volume; a second replica would split them), a PVC for its
# data_dir, a Service for gRPC and metrics.
apiVersion: v1
kind: ConfigMap
metadata:
  name: cl4ad-server
data:
  server.toml: |
    grpc_addr = "0.0.0.0:50051"
    metrics_addr = "0.0.0.0:9464"
    data_dir = "/var/lib/cl4ad"
    snapshot_interval_secs = 5.0
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: cl4ad-server
  labels: {app: cl4ad-server}
spec:
  serviceName: cl4ad-server
  replicas: 1
  selector:
    matchLabels: {app: cl4ad-server}
  template:
    metadata:
      labels: {app: cl4ad-server}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 30 # SIGTERM → drain + final snapshot
      containers:
        - name: server
          image: cl4ad/server:0.1.0 # built from this repo: cargo build --release -p cl4ad-server
          args: ["--config", "/etc/cl4ad/server.toml"]
          ports:
            - {name: grpc, containerPort: 50051}
            - {name: metrics, containerPort: 9464}
          readinessProbe:
            grpc: {port: 50051, service: cl4ad.v1.Curriculum}
            periodSeconds: 5
          livenessProbe:
            httpGet: {path: /health, port: metrics}
            periodSeconds: 10
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {memory: 4Gi}
          volumeMounts:
            - {name: config, mountPath: /etc/cl4ad}
            - {name: data, mountPath: /var/lib/cl4ad}
      volumes:
        - name: config
          configMap: {name: cl4ad-server}
  volumeClaimTemplates:
    - metadata: {name: data}
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 10Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: cl4ad-server
  labels: {app: cl4ad-server}
spec:
  selector: {app: cl4ad-server}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc, appProtocol: grpc}
    - {name: metrics, port: 9464, targetPort: metrics}
