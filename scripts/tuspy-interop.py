#!/usr/bin/env python3
"""Uploads FILE to an Orchesis server with the independent tus client `tuspy`.

Usage: tuspy-interop.py BASE_URL TOKEN TAKE_ID FILE

Sends the file in 5 MiB chunks with the metadata the server binds an upload by (take,
filename, kind, and the whole file's sha256), then prints `upload-url: URL` on the last
line. Called by the `interop` integration test; exits non-zero on any failure.
"""

import hashlib
import os
import sys
from importlib.metadata import version

from tusclient import client

CHUNK_BYTES = 5 * 1024 * 1024


def main() -> int:
    if len(sys.argv) != 5:
        print(__doc__, file=sys.stderr)
        return 2
    base, token, take, path = sys.argv[1:]
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    tus = client.TusClient(
        base.rstrip("/") + "/api/v1/uploads",
        headers={"Authorization": f"Bearer {token}"},
    )
    uploader = tus.uploader(
        path,
        chunk_size=CHUNK_BYTES,
        metadata={
            "take": take,
            "filename": os.path.basename(path),
            "kind": "video",
            "sha256": digest.hexdigest(),
        },
    )
    uploader.upload()
    if uploader.offset != os.path.getsize(path):
        print(f"tuspy stopped at offset {uploader.offset}", file=sys.stderr)
        return 1
    print(f"tuspy {version('tuspy')}: {uploader.offset} bytes in {CHUNK_BYTES}-byte chunks")
    print(f"upload-url: {uploader.url}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
