"""A torch module as an ONNX graph: the exporter and its settings, one place for the model
export (:mod:`models.export`) and the cached feature prefix (:mod:`models.features`)."""

from __future__ import annotations

from pathlib import Path

import onnx
import torch

OPSET = 18


def export_module(
    model: torch.nn.Module, x: torch.Tensor, input_name: str, output_name: str, path: Path
) -> onnx.ModelProto:
    """Export ``model`` (in eval mode; one input, one output, the batch axis symbolic)
    to ``path`` and return the graph read back (the caller may add metadata and save it
    again)."""
    import contextlib
    import io
    import warnings

    with contextlib.redirect_stdout(io.StringIO()), torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's deprecation notes
        torch.onnx.export(
            model,
            (x,),
            str(path),
            input_names=[input_name],
            output_names=[output_name],
            opset_version=OPSET,
            dynamo=False,
            dynamic_axes={input_name: {0: "N"}, output_name: {0: "N"}},
            verbose=False,
        )
    return onnx.load_model(str(path))
