# kubectl create secret generic layup-tokens \
#   --from-literal=LAYUP_TOKENS='<mes-token>=submit+read,<cell-token>=cell+read'
apiVersion: v1
kind: Secret
metadata:
  name: layup-tokens
type: Opaque
stringData:
  LAYUP_TOKENS: "change-me-mes-0000000000000000=submit+read,change-me-cell-000000000000000=cell+read"
