"""API-key check for mutating endpoints: active only when LANECHANGE_API_KEY (ServerSettings.api_key) is set."""

from __future__ import annotations

import hmac

from fastapi import APIRouter, Request, Security
from fastapi.security import APIKeyHeader
from pydantic import BaseModel

from lanechange.server.errors import ApiError

API_KEY_HEADER = "X-API-Key"
_header = APIKeyHeader(
    name=API_KEY_HEADER,
    auto_error=False,
    description="Required on POST / DELETE endpoints when the server runs with LANECHANGE_API_KEY set.",
)


def key_ok(expected: str | None, given: str | None) -> bool:
    """True when no key is configured or `given` equals it (constant-time comparison)."""
    if not expected:
        return True
    if not given:
        return False
    return hmac.compare_digest(given.encode("utf-8", "surrogateescape"), expected.encode("utf-8", "surrogateescape"))


def request_key(request: Request) -> str | None:
    """The key a request presents: the X-API-Key header, else an `api_key` query parameter (for links and
    WebSockets, which cannot set headers)."""
    return request.headers.get(API_KEY_HEADER) or request.query_params.get("api_key")


async def require_api_key(request: Request, key: str | None = Security(_header)) -> None:
    """Dependency of every mutating route: 401 on a missing or wrong X-API-Key when a key is configured."""
    if not key_ok(request.app.state.settings.api_key, key):
        raise ApiError(401, f"missing or wrong {API_KEY_HEADER} header")


class KeyCheckOut(BaseModel):
    """The answer of GET /api/auth: the server needs a key (`required`) and the one presented works (`ok`)."""

    required: bool
    ok: bool


router = APIRouter(prefix="/api/auth", tags=["meta"])


@router.get("", response_model=KeyCheckOut, operation_id="checkApiKey")
async def check_api_key(request: Request) -> dict[str, bool]:
    """Whether this server needs an API key and whether the X-API-Key header presented is right; changes nothing
    and needs no key itself, so the browser UI can say so before a request fails (issue 21 item 1)."""
    expected = request.app.state.settings.api_key
    return {"required": bool(expected), "ok": key_ok(expected, request.headers.get(API_KEY_HEADER))}
