"""A local S3-compatible server for tests: moto in server mode on 127.0.0.1, a free port.

Credentials and the endpoint go into the environment (AWS_*), which is how s3fs in
this process and in every Dask worker process started afterwards finds the server.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

ENV = ("AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY", "AWS_ENDPOINT_URL", "AWS_DEFAULT_REGION")


@contextlib.contextmanager
def s3_server(bucket: str = "geovo-test") -> Iterator[str]:
    """Yields the bucket name; the server lives for the block."""
    import boto3
    import s3fs
    from moto.server import ThreadedMotoServer

    s3fs.S3FileSystem.clear_instance_cache()  # an instance made for an older endpoint

    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    saved = {k: os.environ.get(k) for k in ENV}
    os.environ.update(AWS_ACCESS_KEY_ID="testing", AWS_SECRET_ACCESS_KEY="testing",
                      AWS_ENDPOINT_URL=f"http://{host}:{port}", AWS_DEFAULT_REGION="us-east-1")
    try:
        boto3.client("s3").create_bucket(Bucket=bucket)
        yield bucket
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        server.stop()
