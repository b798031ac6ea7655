"""The shared secret of the actor/learner transport: read once, sent with every call, checked by the server.

Both sides read the token from `REBOOT_TRANSPORT_TOKEN`, or from the file `transport.token_file` names (which
wins when set). The learner's gRPC server runs `TokenInterceptor`, which answers UNAUTHENTICATED to any call
without the token before it reaches a handler, so an unauthenticated peer can neither send episodes nor pull
weights. The comparison is constant-time.
"""

from __future__ import annotations

import hmac
import logging
import os
import stat
from pathlib import Path

from reboot_lerobot.loop.transport_guard import RateLimitedLog

logger = logging.getLogger(__name__)

TOKEN_ENV = "REBOOT_TRANSPORT_TOKEN"
METADATA_KEY = "authorization"
MIN_TOKEN_CHARS = 16
HOW_TO = (
    f"export {TOKEN_ENV}=$(python -c 'import secrets; print(secrets.token_hex(32))') with the same value "
    f"for the actor and the learner, or write it to a file and pass --transport.token_file=<file> to both"
)


def load_token(token_file: str | None = None) -> str:
    """The shared secret, from `token_file` or `$REBOOT_TRANSPORT_TOKEN`; raises with the fix when absent."""
    if token_file:
        path = Path(token_file).expanduser()
        try:
            token = path.read_text().strip()
        except OSError as e:
            raise ValueError(f"transport.token_file={token_file} cannot be read ({e}); {HOW_TO}") from e
        if path.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
            logger.warning("%s is readable by other users; chmod 600 it", path)
        source = f"transport.token_file={token_file}"
    else:
        token = os.environ.get(TOKEN_ENV, "").strip()
        source = TOKEN_ENV
    if not token:
        raise ValueError(f"the actor/learner transport needs a shared secret and none is set; {HOW_TO}")
    if len(token) < MIN_TOKEN_CHARS:
        raise ValueError(
            f"the token from {source} has {len(token)} characters; use at least {MIN_TOKEN_CHARS} "
            f"(e.g. 64 hex digits); {HOW_TO}"
        )
    return token


def call_metadata(token: str) -> tuple[tuple[str, str], ...]:
    """Metadata the actor attaches to every call."""
    return ((METADATA_KEY, f"Bearer {token}"),)


def token_interceptor(token: str, log: RateLimitedLog | None = None):
    """A `grpc.ServerInterceptor` that rejects every call without `Bearer <token>`; the refusals are logged
    through `log`, a few lines per window and a count, so a flood of bad calls cannot flood the log."""
    import grpc

    log = log or RateLimitedLog(logger)

    expected = f"Bearer {token}".encode()

    def deny(handler: grpc.RpcMethodHandler) -> grpc.RpcMethodHandler:
        def abort(_request, context: grpc.ServicerContext):
            context.abort(grpc.StatusCode.UNAUTHENTICATED, f"missing or wrong transport token ({TOKEN_ENV})")

        if handler.request_streaming and handler.response_streaming:
            return grpc.stream_stream_rpc_method_handler(abort)
        if handler.request_streaming:
            return grpc.stream_unary_rpc_method_handler(abort)
        if handler.response_streaming:
            return grpc.unary_stream_rpc_method_handler(abort)
        return grpc.unary_unary_rpc_method_handler(abort)

    class TokenInterceptor(grpc.ServerInterceptor):
        def intercept_service(self, continuation, handler_call_details):
            given = dict(handler_call_details.invocation_metadata or ()).get(METADATA_KEY, "")
            handler = continuation(handler_call_details)
            if handler is None or hmac.compare_digest(str(given).encode(), expected):
                return handler
            log.warning(
                "unauthenticated", "rejected an unauthenticated call to %s", handler_call_details.method
            )
            return deny(handler)

    return TokenInterceptor()
