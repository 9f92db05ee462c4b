# Many workers on many machines against one learner (DESIGN.md §5), with Kustomize. The root is
# deploy/, not deploy/k8s/, so that the ConfigMap can be generated from deploy/experiments/
# (Kustomize's default load restrictor refuses files outside the kustomization's folder):
#
#   deploy/make-secrets.sh --out deploy/k8s/secrets \
#       --names reps-learner,reps-learner.reps.svc,reps-learner.reps.svc.cluster.local
#   kubectl apply -k deploy                # namespace reps; image np-reps:latest (deploy/Dockerfile)
#   kubectl -n reps scale deployment/reps-sim --replicas=8
#   kubectl -n reps exec statefulset/reps-learner -- reps-cli --server=127.0.0.1:50051 \
#       --tls_ca=/secrets/server.pem --token_file=/secrets/admin.token curve --experiment=pendulum
#
# `kubectl kustomize deploy` prints what would be applied. Not applied in this project's CI
# machine (no cluster there); see deploy/README.md.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: reps
resources:
  - k8s/namespace.yaml
  - k8s/learner.yaml
  - k8s/workers.yaml
# Every config in deploy/experiments/, mounted at /etc/reps/experiments in the learner.
configMapGenerator:
  - name: reps-experiments
    files:
      - experiments/pendulum.textproto
      - experiments/pendulum-demo.textproto
      - experiments/pendulum-down.textproto
      - experiments/pendulum-exact-dual.textproto
      - experiments/reaching.textproto
      - experiments/puddle.textproto
      - experiments/robot-vision.textproto
      - experiments/robot-joints.textproto
# What deploy/make-secrets.sh --out deploy/k8s/secrets writes (that folder ignores itself in git).
secretGenerator:
  - name: reps-secrets
    files:
      - k8s/secrets/server.pem
      - k8s/secrets/server.key
      - k8s/secrets/tokens
      - k8s/secrets/admin.token
      - k8s/secrets/worker.token
