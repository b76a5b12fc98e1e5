"""The revisions of the store's schema, oldest first (ids 0001, 0002, ...)."""
