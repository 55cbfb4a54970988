"""The sentence catalog (calib_core/catalog/) for clients that render server sentences."""

from __future__ import annotations

import hashlib
import json

from fastapi import APIRouter, Request, Response

from calib_core import catalog

router = APIRouter(tags=["catalog"])


def _body(lang: str) -> tuple[bytes, str]:
    data = json.dumps(catalog.templates(lang), ensure_ascii=False, sort_keys=True).encode()
    return data, '"' + hashlib.sha256(data).hexdigest()[:16] + '"'


@router.get("/catalog/{lang}")
def get_catalog(lang: str, request: Request) -> Response:
    """Every server sentence template ``{code: text with {param}s}`` in ``lang`` (en, zh-CN)."""
    data, etag = _body(catalog.normalize_lang(lang))
    headers = {"ETag": etag, "Cache-Control": "public, max-age=300",
               "Content-Language": catalog.normalize_lang(lang)}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=headers)
    return Response(data, media_type="application/json", headers=headers)
