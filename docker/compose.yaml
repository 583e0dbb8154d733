# anistitch with its embedded SQLite store on a volume:
#   docker compose -f docker/compose.yaml up --build
# Two replicas on one PostgreSQL (ports 8081 and 8082):
#   docker compose -f docker/compose.yaml --profile postgres up --build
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

  # Scale-out: two replicas sharing one PostgreSQL (plans, artefacts, jobs
  # and the queue all live there, so any replica answers any URL, and the
  # jobs of a replica that dies are taken over by the other).
  replica-a: &replica
    profiles: ["postgres"]
    image: anistitch:latest
    depends_on:
      postgres:
        condition: service_healthy
    ports:
      - "8081:8080"
    volumes:
      - replica-a-data:/data
    environment:
      RUST_LOG: info
      ANISTITCH_DATABASE_URL: postgres://anistitch:anistitch@postgres:5432/anistitch
    stop_grace_period: 70s
    restart: unless-stopped

  replica-b:
    <<: *replica
    ports:
      - "8082:8080"
    volumes:
      - replica-b-data:/data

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
  replica-a-data:
  replica-b-data:
  postgres-data:
