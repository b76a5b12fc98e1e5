"""Persistence: the tables (SQLite or PostgreSQL), their migrations, one repository per resource
behind typed records, the writer thread of the hot writes, leases per vessel, change notices and
their replication to the other replicas. Imports nothing of the API, the views or the compute."""
