"""The HTTP API (v1): routes, schemas, dependencies, refusals, middleware, tokens and rate limits.

It owns the contract: what a request may carry (:mod:`service.api.schemas`), how a refusal names
the field and the reason (:mod:`service.api.errors`), who may call what (:mod:`service.api.auth`).
Handlers stay thin: they validate, call the store, the views or the compute, and answer.
"""
