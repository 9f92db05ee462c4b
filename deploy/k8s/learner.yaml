# The learner: one replica (it owns the experiments and their SQLite store), a volume that
# survives restarts and rescheduling, TLS and bearer tokens from the reps-secrets Secret, the
# experiment configs from the reps-experiments ConfigMap. Probes use the metrics page's
# /healthz (plain HTTP inside the pod network; gRPC health checking is served too, behind TLS).
apiVersion: v1
kind: Service
metadata:
  name: reps-learner
  labels: {app: reps-learner}
spec:
  selector: {app: reps-learner}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc}
    - {name: metrics, port: 9090, targetPort: metrics}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: reps-learner
spec:
  serviceName: reps-learner
  replicas: 1            # one learner per store: do not scale up
  selector:
    matchLabels: {app: reps-learner}
  template:
    metadata:
      labels: {app: reps-learner}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
    spec:
      securityContext:
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        runAsNonRoot: true
      terminationGracePeriodSeconds: 45   # > --shutdown_grace: a running update is stored
      containers:
        - name: reps-server
          image: np-reps:latest
          args:
            - reps-server
            - --listen=0.0.0.0:50051
            - --data_dir=/data
            - --experiments=/etc/reps/experiments/pendulum.textproto
            - --tls_cert=/secrets/server.pem
            - --tls_key=/secrets/server.key
            - --tokens_file=/secrets/tokens
            - --metrics_port=9090
            - --metrics_host=0.0.0.0
            - --shutdown_grace=30s
          ports:
            - {name: grpc, containerPort: 50051}
            - {name: metrics, containerPort: 9090}
          readinessProbe:
            httpGet: {path: /healthz, port: metrics}
            periodSeconds: 5
          livenessProbe:
            httpGet: {path: /healthz, port: metrics}
            initialDelaySeconds: 30
            periodSeconds: 20
            failureThreshold: 6   # an update can keep the CPU busy; do not kill for that
          # Half a CPU requested, so that the pod schedules on a 2-core node (the project's
          # reference machine; system pods take part of it, so a request of 2 never fits). Each
          # experiment's update is one busy thread in bursts; the limit lets it use both cores.
          resources:
            requests: {cpu: 500m, memory: 1Gi}
            limits: {cpu: "2", memory: 4Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
          volumeMounts:
            - {name: data, mountPath: /data}
            - {name: secrets, mountPath: /secrets, readOnly: true}
            - {name: experiments, mountPath: /etc/reps/experiments, readOnly: true}
      volumes:
        - name: secrets
          secret: {secretName: reps-secrets, defaultMode: 0440}
        - name: experiments
          configMap: {name: reps-experiments}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 5Gi}
