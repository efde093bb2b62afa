# docker compose -f deploy/compose.yaml up --build
# Tokens come from the environment (.env next to this file or the shell):
#   LAYUP_TOKENS="<mes-token>=submit+read,<cell-token>=cell+read,<viewer-token>=read"
services:
  layup:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    image: layup-planner:latest
    restart: unless-stopped
    environment:
      LAYUP_TOKENS: ${LAYUP_TOKENS:?set LAYUP_TOKENS (token=role+role,...)}
      LAYUP_WORKERS: ${LAYUP_WORKERS:-2}
      LAYUP_LOG: info
    ports:
      - "8080:8080"
      - "50051:50051"
    volumes:
      - layup-data:/var/lib/layup
    stop_grace_period: 40s
volumes:
  layup-data:
