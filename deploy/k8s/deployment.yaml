# One replica: the queue lives in a SQLite file on a ReadWriteOnce volume. `Recreate` so the old
# pod has released the file (its running jobs went back to the queue on SIGTERM) before the new
# one starts.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: layup
  labels: {app: layup}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app: layup}
  template:
    metadata:
      labels: {app: layup}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 45
      securityContext:
        runAsNonRoot: true
        fsGroup: 999
      containers:
        - name: layup
          image: layup-planner:latest
          args: ["serve"]
          env:
            - {name: LAYUP_DB, value: "sqlite:///var/lib/layup/layup.db"}
            - {name: LAYUP_HTTP, value: "0.0.0.0:8080"}
            - {name: LAYUP_GRPC, value: "0.0.0.0:50051"}
            - {name: LAYUP_WORKERS, value: "2"}
          envFrom:
            - secretRef: {name: layup-tokens}
          ports:
            - {name: http, containerPort: 8080}
            - {name: grpc, containerPort: 50051}
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
          resources:
            requests: {cpu: "2", memory: 1Gi}
            limits: {memory: 4Gi}
          volumeMounts:
            - {name: data, mountPath: /var/lib/layup}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: layup-data}
