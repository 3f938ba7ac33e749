"""`sagjax app`: the crew's browser app (click, measure, review, save).

`create_app(folder)` builds the FastAPI application (`sagjax.app._server`);
`sagjax app [FOLDER]` serves it with uvicorn (`sagjax.app._cli`). FastAPI is
imported only when an app is created, so `import sagjax` stays light.
"""

from __future__ import annotations

__all__ = ["create_app"]


def create_app(folder, **kw):
    """The app serving `folder` (see `sagjax.app._server.create_app`)."""
    from ._server import create_app as _create

    return _create(folder, **kw)
