"""viser's client page served from the explorer's own origin, with the explorer's key guard.

viser 1.1 ships its browser client as one file (``viser/client/build/index.html``). The
page at ``/`` embeds it in an iframe; served from viser's port the iframe is another origin,
so nothing of ours can run inside it. Served here (``/viser/``, the same file with one
``<script>`` added) it is the page's own origin and loads ``/static/viser_keys.js``, which
keeps keys pressed in a control (a slider, a text field, a dropdown) from reaching viser's
keyboard camera: viser 1.1 skips only INPUT/TEXTAREA/SELECT targets, so the arrow keys that
move a focused slider also turned the camera. The client connects to viser's websocket
given in ``?websocket=``, whose handshake accepts this origin (:mod:`app.guard`).
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import Response

#: added before ``</head>`` of viser's page
KEY_GUARD = b'<script src="/static/viser_keys.js"></script>'


def viser_client_html() -> bytes:
    """viser's client page with the key guard added (raises ``RuntimeError`` if the page
    cannot be found or has no ``</head>``: a viser upgrade changed its build)."""
    import viser

    path = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
    if not path.is_file():
        raise RuntimeError(f"viser's client page not found at {path}")
    html = path.read_bytes()
    if b"</head>" not in html:
        raise RuntimeError(f"viser's client page {path} has no </head>: cannot add the key guard")
    return html.replace(b"</head>", KEY_GUARD + b"</head>", 1)


def mount_viser_page(app: FastAPI) -> None:
    """Serve :func:`viser_client_html` at ``/viser/`` (read once, from memory)."""
    body = viser_client_html()

    @app.get("/viser/", include_in_schema=False)
    async def viser_page() -> Response:
        return Response(body, media_type="text/html", headers={"cache-control": "no-cache"})
