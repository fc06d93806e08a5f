"""The ONNX model stack: contract and manifest, loading and verification, the paper's networks, training,
export, and import of the authors' checkpoints."""
