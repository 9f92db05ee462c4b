# Many workers on many machines against one learner (DESIGN.md §5), with Kustomize:
#
#   deploy/make-secrets.sh --out deploy/k8s/secrets --names reps-learner,reps-learner.reps.svc,reps-learner.reps.svc.cluster.local
#   kubectl apply -k deploy/k8s            # namespace reps; image np-reps:latest (deploy/Dockerfile)
#   kubectl -n reps scale deployment/reps-sim --replicas=8
#   kubectl -n reps exec statefulset/reps-learner -- reps-cli --server=127.0.0.1:50051 \
#       --tls_ca=/secrets/server.pem --token_file=/secrets/admin.token curve --experiment=pendulum
#
# Not applied in this project's CI machine (no cluster there); see deploy/README.md.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: reps
resources:
  - namespace.yaml
  - learner.yaml
  - workers.yaml
configMapGenerator:
  - name: reps-experiments
    files:
      - ../experiments/pendulum.textproto
      - ../experiments/reaching.textproto
      - ../experiments/puddle.textproto
      - ../experiments/robot-vision.textproto
secretGenerator:
  - name: reps-secrets
    files:
      - secrets/server.pem
      - secrets/server.key
      - secrets/tokens
      - secrets/admin.token
      - secrets/worker.token
