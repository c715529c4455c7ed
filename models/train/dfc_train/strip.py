"""Removes the exporter's debugging metadata from ONNX models, in place.

The dynamo exporter writes, per node and per value, the Python stack trace that made it, the
module hierarchy, the FX node and name scopes (``metadata_props``): the exporting machine's source
and site-packages paths, which then end up in every binary that embeds the model. None of it is
read at inference; the weights, the graph and every output stay bit for bit the same.

Usage (from ``models/train``)::

    python -m dfc_train.strip ../dfc_indoor.onnx ../dfc_outdoor.onnx
"""

from __future__ import annotations

import argparse
from pathlib import Path

import onnx


def _strip_graph(graph: onnx.GraphProto) -> int:
    n = 0
    for node in graph.node:
        n += len(node.metadata_props)
        del node.metadata_props[:]
        node.doc_string = ""
        for attr in node.attribute:
            if attr.type == onnx.AttributeProto.GRAPH:
                n += _strip_graph(attr.g)
            for g in attr.graphs:
                n += _strip_graph(g)
    for v in list(graph.value_info) + list(graph.input) + list(graph.output):
        n += len(v.metadata_props)
        del v.metadata_props[:]
        v.doc_string = ""
    for t in graph.initializer:
        n += len(t.metadata_props)
        del t.metadata_props[:]
    graph.doc_string = ""
    return n


def strip_metadata(path: str | Path) -> int:
    """Strips ``path`` in place and returns how many metadata entries were removed. The model's
    own ``metadata_props`` (none are written by the exporter) are kept."""
    path = Path(path)
    model = onnx.load(str(path))
    n = _strip_graph(model.graph)
    for f in model.functions:
        for node in f.node:
            n += len(node.metadata_props)
            del node.metadata_props[:]
            node.doc_string = ""
    model.doc_string = ""
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description="Strip exporter metadata (stack traces, paths) from ONNX models in place.")
    ap.add_argument("models", nargs="+")
    for p in ap.parse_args().models:
        print(f"{p}: {strip_metadata(p)} metadata entries removed")


if __name__ == "__main__":
    main()
