"""Upload bodies parsed in a worker process: a station's multipart (image + cloud + tcp)
becomes arrays there, never on the server's event loop or in its threads (backend/workers.py
says why and how it is bounded); a bundle goes further (backend/bundle_prep.py). :func:`run`
runs either job and answers its failures.

The station route reads the raw body (its size capped by ``BodyLimit``, its pace by
``BodyDeadline``) and hands it over as bytes; the worker runs Starlette's own multipart parser
with the route's limits (files, fields, 1 MB per field), then the core readers. Errors come
back as the same documented bodies as before: a malformed multipart is the framework's 400
(answered 422 ``invalid_request``), a bad file the core's ``InvalidInputError``/``TooLargeError``
(422/413), plus ``upload_timeout`` (422) past ``Settings.parse_timeout_s`` (a named step of a
job past its own limit: ``analysis_timeout``), ``too_large`` (413) past the worker's memory cap
and ``busy_workers`` (503) when the pool's queue is full.
With ``parse_timeout_s`` None the same jobs run in the calling thread (tests, CLI-like use).
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

from starlette.exceptions import HTTPException

from calib_core.errors import InvalidInputError
from calib_core.messages import sentence

from . import workers
from .errors import ApiError, PayloadTooLarge, Unprocessable


class WorkersBusy(ApiError):
    status = 503
    code = "busy_workers"


def parse_tcp(value) -> list[float] | None:
    """The multipart ``tcp`` field: ``[x, y, z]`` or ``x, y, z`` (mm); None when absent."""
    if value is None or value == "":
        return None
    text = str(value).strip()
    try:
        v = json.loads(text if text.startswith("[") else f"[{text}]")
    except (ValueError, RecursionError):
        raise InvalidInputError(message_code="err_station_tcp_text", params={"value": repr(text)},
                                field="tcp") from None
    return v


def parse_form(body: bytes, content_type: str, *, max_files: int, max_fields: int):
    """Starlette's multipart parser on an in-memory body (in the worker)."""
    from starlette.datastructures import Headers
    from starlette.formparsers import MultiPartParser

    async def stream():
        for k in range(0, len(body), 1 << 20):
            yield body[k:k + (1 << 20)]
        yield b""

    async def parse():
        parser = MultiPartParser(Headers({"content-type": content_type}), stream(),
                                 max_files=max_files, max_fields=max_fields)
        return await parser.parse()

    return asyncio.run(parse())


def form_file(form, key: str):
    from starlette.datastructures import UploadFile

    f = form.get(key)
    if not isinstance(f, UploadFile):
        return None, None
    f.file.seek(0)
    data = f.file.read()
    f.file.close()
    return data, f.filename


def station_upload_job(body: bytes, content_type: str) -> dict[str, Any]:
    """A station's multipart body → ``{image, cloud (mm), tcp, image_name, cloud_name}``."""
    from calib_core.formats import load_cloud, load_image

    form = parse_form(body, content_type, max_files=4, max_fields=16)
    image, image_name = form_file(form, "image")
    cloud, cloud_name = form_file(form, "cloud")
    if image is None or cloud is None:
        raise InvalidInputError(message_code="err_station_two_files",
                                hint_code="hint_station_two_files")
    tcp = parse_tcp(form.get("tcp"))
    units = str(form.get("units") or "mm")
    img = load_image(image, name=image_name or "image.png")
    cld = load_cloud(cloud, name=cloud_name or "cloud.npy", units=units,
                     image_shape=img.shape[:2]).xyz
    return {"image": img, "cloud": cld, "tcp": tcp, "units": units,
            "image_name": image_name, "cloud_name": cloud_name}


#: what was being read (the sentences' ``what`` param): its sentence code
WHAT = {"station upload": "upload_what_station", "bundle": "upload_what_bundle"}


def run(job, args: tuple, timeout_s: float | None, what: str) -> Any:
    """``job(*args)`` in a worker within ``timeout_s``, its failures as API errors;
    ``what``: a key of :data:`WHAT`."""
    what_item = sentence(WHAT[what])
    if timeout_s is None:
        try:
            return job(*args)
        except Exception as e:
            if type(e).__name__ == "MultiPartException":
                raise HTTPException(400, detail=e.message) from None
            raise
    try:
        return workers.POOL.run(job, args, timeout_s=timeout_s)
    except workers.MultipartError as e:
        raise HTTPException(400, detail=str(e)) from None
    except workers.JobTimeout as e:
        if e.step is not None:  # a step the job named: a station's analysis (bundle_prep)
            from .analyzer import analysis_timeout

            raise analysis_timeout(e.step, e.timeout_s) from None
        raise Unprocessable(
            code="upload_timeout", message_code="err_upload_timeout",
            params={"what": what_item, "s": f"{timeout_s:g}"},
            hint_items=[sentence("hint_upload_timeout")], timeout_s=timeout_s) from None
    except workers.JobOutOfMemory as e:
        raise PayloadTooLarge(
            code="too_large", message_code="err_upload_memory",
            params={"what": what_item, "mb": str(e.limit_mb)},
            hint_items=[sentence("hint_upload_memory")], limit_mb=e.limit_mb) from None
    except workers.WorkerDied:
        raise Unprocessable(
            code="invalid_input", message_code="err_upload_reader_died",
            params={"what": what_item}, hint_items=[sentence("hint_upload_reader_died")]) from None
    except workers.PoolBusy as e:
        raise busy(e) from None


def busy(e: workers.PoolBusy) -> WorkersBusy:
    return WorkersBusy(
        code="busy_workers", message_code="err_busy_workers",
        params={"running": str(e.running), "waiting": str(e.waiting)},
        hint_items=[sentence("hint_retry_seconds")], running=e.running, waiting=e.waiting)


def warm() -> None:
    """Start an upload worker ahead of the first upload (called at app startup)."""
    import threading

    threading.Thread(target=workers.POOL.warm, daemon=True, name="upload-warm").start()
