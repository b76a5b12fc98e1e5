"""The HTTP API (v1) and the replica it serves: routes, schemas, dependencies, refusals,
middleware, tokens and rate limits; the container of the replica's parts (:mod:`.deps`) and the
other replicas' changes applied to them (:mod:`.replication`). The top part: it may import the
compute, the views and the store.

It owns the contract: what a request may carry (:mod:`service.api.schemas`), how a refusal names
the field and the reason (:mod:`service.api.errors`), who may call what (:mod:`service.api.auth`).
Handlers stay thin: they validate, call the store, the views or the compute, and answer.
"""
