"""Tokens: a vessel's gateway token (rotated), and read-only tokens (issued, listed, revoked)."""

from __future__ import annotations

import uuid
from typing import Annotated

from fastapi import APIRouter, Path, Response

from service.api.auth import hash_token, new_gateway_token, new_read_token
from service.api.deps import Admin, Svc, WritableVessel
from service.api.errors import FieldError
from service.api.openapi import ERRORS
from service.api.schemas.tokens import GatewayTokenOut, ReadTokenCreate, ReadTokenCreated, ReadTokenOut

router = APIRouter(responses=ERRORS)


@router.post("/v1/vessels/{vessel_id}/token", response_model=GatewayTokenOut)
def rotate_gateway_token(access: WritableVessel, svc: Svc) -> GatewayTokenOut:
    """A new gateway token for the vessel (the admin, or the vessel's gateway itself; 403 naming
    ``authorization`` for a read-only token); the old one stops working at once."""
    who, vessel = access
    vid = vessel.vessel_id
    if who.role not in ("admin", "gateway"):
        raise FieldError(403, "authorization", "a read-only token cannot rotate the gateway token")
    token = new_gateway_token()
    if not svc.store.tokens.set_gateway(vid, hash_token(token)):
        raise FieldError(404, "vessel_id", f"vessel {vid!r} is not registered")
    svc.tokens.forget(vessel_id=vid)
    # (read-only tokens of the vessel were dropped from the cache too; the store still has them)
    return GatewayTokenOut(vessel_id=vid, gateway_token=token)


@router.post("/v1/tokens", status_code=201, response_model=ReadTokenCreated)
def create_read_token(body: ReadTokenCreate, svc: Svc, _admin: Admin) -> ReadTokenCreated:
    """A read-only token for one vessel (``vessel_id``; 404 naming it if it is not registered)
    or for the whole fleet (no ``vessel_id``); the token is in the answer, once."""
    if body.vessel_id is not None and svc.directory.vessel(body.vessel_id) is None:
        raise FieldError(404, "vessel_id", f"vessel {body.vessel_id!r} is not registered")
    token = new_read_token()
    record = svc.store.tokens.create_reader(uuid.uuid4().hex, hash_token(token), body.vessel_id, body.label)
    return ReadTokenCreated(**record.to_out(), token=token)


@router.get("/v1/tokens", response_model=list[ReadTokenOut])
def list_read_tokens(svc: Svc, _admin: Admin) -> list[ReadTokenOut]:
    """Every read-only token (never the token itself), oldest first."""
    return [ReadTokenOut(**r.to_out()) for r in svc.store.tokens.list_readers()]


@router.delete("/v1/tokens/{token_id}", status_code=204)
def revoke_read_token(token_id: Annotated[str, Path(pattern=r"^[0-9a-f]{32}$")], svc: Svc, _admin: Admin) -> Response:
    """Revoke a read-only token at once; 404 naming ``token_id`` if there is none."""
    token_hash = svc.store.tokens.delete_reader(token_id)
    if token_hash is None:
        raise FieldError(404, "token_id", f"no read-only token {token_id!r}")
    svc.tokens.forget(token_hash=token_hash)
    return Response(status_code=204)
