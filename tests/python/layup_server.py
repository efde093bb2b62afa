"""Shared by the Python gRPC clients: start `layup serve` on free ports with a throwaway database
and open a channel whose message types come from the server's reflection service only."""

import json
import os
import subprocess
import tempfile

import grpc
from google.protobuf import descriptor_pool
from grpc_reflection.v1alpha.proto_reflection_descriptor_database import (
    ProtoReflectionDescriptorDatabase,
)


def start(binary):
    """The server process and its bound addresses ({"http": ..., "grpc": ...})."""
    tmp = tempfile.mkdtemp()
    server = subprocess.Popen(
        [binary, "serve", "--http", "127.0.0.1:0", "--grpc", "127.0.0.1:0",
         "--db", f"sqlite://{tmp}/py.db", "--workers", "1"],
        stdout=subprocess.PIPE, env={**os.environ, "LAYUP_LOG": "warn"})
    return server, json.loads(server.stdout.readline())


def connect(grpc_addr):
    """A ready channel and a descriptor pool filled by reflection."""
    channel = grpc.insecure_channel(grpc_addr)
    grpc.channel_ready_future(channel).result(timeout=10)
    return channel, descriptor_pool.DescriptorPool(ProtoReflectionDescriptorDatabase(channel))
