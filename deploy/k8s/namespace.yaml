apiVersion: v1
kind: Namespace
metadata:
  name: smagrip
  labels:
    app.kubernetes.io/part-of: smagrip
