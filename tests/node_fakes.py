"""The transport's side of the controller node, faked, so a test drives ``Node.handle`` in process."""

from __future__ import annotations

import json


class FakeQuery:
    """A Zenoh query as the node's loop sees it (payload in, one reply out)."""

    def __init__(self, payload: bytes):
        self.payload, self.replies = payload, []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def reply(self, key: str, data: bytes) -> None:
        self.replies.append(json.loads(data))


class FakePublisher:
    """The node's publisher of commands: keeps what it was given."""

    def __init__(self):
        self.sent: list[bytes] = []

    def put(self, data: bytes) -> None:
        self.sent.append(bytes(data))
