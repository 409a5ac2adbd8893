# The API token the grippers' daemons require (they listen on the pod IP, off loopback, and
# refuse to start without one). Left empty on purpose, so an unedited manifest fails loudly
# instead of shipping a known token. Fill it in, or create it instead of applying this file:
#   kubectl -n smagrip create secret generic smagrip-token --from-literal=token="$(openssl rand -hex 32)"
apiVersion: v1
kind: Secret
metadata:
  name: smagrip-token
  namespace: smagrip
  labels:
    app.kubernetes.io/name: smagrip
type: Opaque
stringData:
  token: ""
