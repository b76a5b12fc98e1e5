"""service.api.auth: who a token is (TokenBook over the real repository's lookup, with its cache and
what forgetting does) and what each principal may do (Principal)."""

from __future__ import annotations

import pytest

from service.api.auth import Principal, TokenBook, hash_token, new_gateway_token, new_read_token
from service.store.repositories import Store
from twin_core.twin import TwinRevision
from twin_core.vessel import VesselParams

ADMIN = "adm_secret"


def register(repo: Store, vessel_id: str) -> str:
    token = new_gateway_token()
    initial = TwinRevision.initial(VesselParams.telemetron())
    repo.vessels.create(vessel_id, None, "telemetron", initial.params.to_dict(), hash_token(token), initial)
    return token


def test_tokens_are_random_prefixed_and_stored_as_sha256():
    gw, ro = new_gateway_token(), new_read_token()
    assert gw.startswith("gw_") and ro.startswith("ro_") and len(gw) == len(ro) == 46
    assert new_gateway_token() != gw
    assert hash_token("abc") == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"


def test_the_book_identifies_every_kind_of_token(repo: Store):
    gw = register(repo, "v")
    ro = new_read_token()
    repo.tokens.create_reader("0" * 32, hash_token(ro), "v", None)
    fleet = new_read_token()
    repo.tokens.create_reader("1" * 32, hash_token(fleet), None, None)
    book = TokenBook(ADMIN, repo.tokens.owner)
    assert book.identify(ADMIN) == Principal("admin", None, hash_token(ADMIN))
    assert book.identify(gw) == Principal("gateway", "v", hash_token(gw))
    assert book.identify(ro) == Principal("reader", "v", hash_token(ro))
    assert book.identify(fleet) == Principal("reader", None, hash_token(fleet))
    assert book.identify("gw_unknown") is None and book.identify("") is None and book.identify(None) is None


def test_a_changed_token_counts_once_it_is_forgotten(repo: Store):
    old = register(repo, "v")
    ro = new_read_token()
    repo.tokens.create_reader("0" * 32, hash_token(ro), "v", None)
    book = TokenBook(ADMIN, repo.tokens.owner)
    assert book.identify(old) is not None and book.identify(ro) is not None  # both cached now
    new = new_gateway_token()
    repo.tokens.set_gateway("v", hash_token(new))
    assert book.identify(old) is not None  # the cache: every change goes through forget
    book.forget(vessel_id="v")
    assert book.identify(old) is None and book.identify(new) == Principal("gateway", "v", hash_token(new))
    assert book.identify(ro) is not None  # dropped from the cache with its vessel, still in the store
    repo.tokens.delete_reader("0" * 32)
    book.forget(token_hash=hash_token(ro))
    assert book.identify(ro) is None
    assert book.identify(ADMIN) is not None  # the admin is not in the cache


@pytest.mark.parametrize(
    ("who", "read_a", "read_b", "write_a", "fleet_wide"),
    [
        (Principal("admin"), True, True, True, True),
        (Principal("gateway", "a"), True, False, True, False),
        (Principal("reader", "a"), True, False, False, False),
        (Principal("reader", None), True, True, False, True),
    ],
)
def test_what_a_principal_may_do(who: Principal, read_a: bool, read_b: bool, write_a: bool, fleet_wide: bool):
    assert (who.may_read("a"), who.may_read("b"), who.may_write("a"), who.fleet_wide) == (
        read_a,
        read_b,
        write_a,
        fleet_wide,
    )
    assert not who.may_write("b") or who.role == "admin"
