"""`python -m service.healthcheck`: exit 0 if the local service answers /readyz with 200.

The container HEALTHCHECK and compose's healthcheck run it (a slim image has no curl). It
reads the same settings as the service (HANDTEX_HOST, HANDTEX_PORT) and probes 127.0.0.1
when the service binds every interface.
"""

from __future__ import annotations

import sys
import urllib.error
import urllib.request

from service.config import Settings


def main() -> int:
    settings = Settings()
    host = "127.0.0.1" if settings.host in ("0.0.0.0", "::", "") else settings.host
    url = f"http://{host}:{settings.port}/readyz"
    try:
        with urllib.request.urlopen(url, timeout=4) as response:
            ok = response.status == 200
    except (urllib.error.URLError, OSError) as err:
        print(f"{url}: {err}", file=sys.stderr)
        return 1
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
