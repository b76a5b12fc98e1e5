"""Persistence: the tables (SQLite or PostgreSQL) and their migrations, one repository per
resource behind typed records (:class:`service.store.repositories.Store`), the writer thread of
the hot writes, the directory the hot paths read without a query, leases per vessel and the
change notices the replicas send each other. The lowest part: it imports no other."""
