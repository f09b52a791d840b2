"""The torch-free inference core that both doors open onto: the HTTP service (`service`) and
the batch CLI (`python -m service.batch`).

- `models`: the ONNX files and their checks (`load_models`, `load_frontend`);
- `pipeline`: photo -> hands (`Pipeline`, `Reconstruction`, `HandsResult`, `StageTimer`);
  docs/pipeline.md is the account of its steps;
- `images`: uploaded bytes -> RGB arrays, with the limits on pixels (`decode_image`);
- `encode`, `glb`: results -> hands JSON, PNG, GLB, OBJ (`TopologyCache`);
- `errors`: bad input (`BadInput` and its kinds) with its reason and no transport status;
- `settings`: what the core computes and with which models (`RuntimeSettings`,
  `load_pipeline`);
- `real_photos`: the reader of a folder of real photos (INDEX.json + photos) for measuring.

It holds no HTTP and no argparse. It is a subpackage of `handtex` rather than a top-level
package so that its name cannot collide with an installed one (PyPI's `inference` is a
widely installed package); importing `handtex` does not import it, and nothing else in
`handtex` imports it (tests/test_no_torch.py). Beyond `handtex`'s own dependencies it needs
the `serve` extra's onnxruntime, orjson, isal, simplejpeg and pydantic-settings, not FastAPI.
"""
