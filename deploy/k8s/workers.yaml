# Simulator workers: a Deployment to scale freely. Each pod runs reps-sim with 4 worker threads
# against the learner's Service; worker ids are <hostname>/<pid>/w<i> (reps-sim's default
# --worker_prefix; in a pod the hostname is the pod's name), so the learner's status shows each
# one's policy lag. No --seed: each pod draws its own (printed in its log), so replicas do not
# replay one another's noise. SIGTERM on scale-down or rollout: reps-sim cuts its roll-outs
# short, uploads what it holds and exits 0.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: reps-sim
spec:
  replicas: 4
  selector:
    matchLabels: {app: reps-sim}
  template:
    metadata:
      labels: {app: reps-sim}
    spec:
      securityContext:
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        runAsNonRoot: true
      terminationGracePeriodSeconds: 30   # > reps-sim --drain_timeout (15 s)
      containers:
        - name: reps-sim
          image: np-reps:latest
          args:
            - reps-sim
            - --server=reps-learner:50051
            - --tls_ca=/secrets/server.pem
            - --token_file=/secrets/worker.token
            - --experiment=pendulum
            - --workers=4
            - --rate_hz=10
            - --progress_seconds=30
            - --connect_timeout=300s
          resources:
            requests: {cpu: 250m, memory: 128Mi}
            limits: {memory: 512Mi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
          volumeMounts:
            - {name: secrets, mountPath: /secrets, readOnly: true}
      volumes:
        - name: secrets
          secret:
            secretName: reps-secrets
            defaultMode: 0440
            items:
              - {key: server.pem, path: server.pem}
              - {key: worker.token, path: worker.token}
