apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: layup-data
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 5Gi
