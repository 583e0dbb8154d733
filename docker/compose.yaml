# anistitch with its embedded SQLite store on a volume:
#   docker compose -f docker/compose.yaml up --build
# With PostgreSQL for durable jobs shared by replicas:
#   docker compose -f docker/compose.yaml --profile postgres up --build
# (then set ANISTITCH_DATABASE_URL below, or run the `anistitch-pg` service).
name: anistitch

services:
  anistitch:
    build:
      context: ..
      dockerfile: Dockerfile
    image: anistitch:latest
    ports:
      - "8080:8080"
    volumes:
      - anistitch-data:/data
    environment:
      RUST_LOG: info
      # ANISTITCH_API_KEYS: "change-me-to-a-long-random-key"
    stop_grace_period: 70s
    restart: unless-stopped

  # The same service keeping jobs in PostgreSQL (plans stay in /data).
  anistitch-pg:
    profiles: ["postgres"]
    image: anistitch:latest
    depends_on:
      postgres:
        condition: service_healthy
    ports:
      - "8081:8080"
    volumes:
      - anistitch-pg-data:/data
    environment:
      RUST_LOG: info
      ANISTITCH_DATABASE_URL: postgres://anistitch:anistitch@postgres:5432/anistitch
    stop_grace_period: 70s
    restart: unless-stopped

  postgres:
    profiles: ["postgres"]
    image: postgres:17-bookworm
    environment:
      POSTGRES_USER: anistitch
      POSTGRES_PASSWORD: anistitch
      POSTGRES_DB: anistitch
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U anistitch -d anistitch"]
      interval: 5s
      timeout: 3s
      retries: 10

volumes:
  anistitch-data:
  anistitch-pg-data:
  postgres-data:
