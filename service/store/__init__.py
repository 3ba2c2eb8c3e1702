"""The store layer: the database models and engine, the study state machine, result writes and
reads, stored motions and API tokens (SQLAlchemy 2; SQLite or PostgreSQL)."""
