"""KneeTrack's live server: FastAPI app, per-session pipeline workers, SQLite storage, WebSocket streaming."""
