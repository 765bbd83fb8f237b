//! Metadata store: one contract over SQLite and PostgreSQL.
