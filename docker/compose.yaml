# docker compose -f docker/compose.yaml up --build
services:
  gearuq:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "127.0.0.1:8080:8080"
    environment:
      GEARUQ_ADDR: 0.0.0.0:8080
      GEARUQ_DATABASE_URL: sqlite:///data/gearuq.db
      GEARUQ_LOG: info
      # GEARUQ_WORKERS: "2"
    volumes:
      - gearuq-data:/data
    stop_grace_period: 30s
    restart: unless-stopped

volumes:
  gearuq-data:
