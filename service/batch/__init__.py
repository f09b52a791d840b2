"""`python -m service.batch`: photos, folders and videos through the service's pipeline, no server.

The same `handtex.runtime.pipeline.Pipeline` as `/reconstruct` (torch-free, onnxruntime), run over
many inputs: `inputs` finds and reads them (and picks a shard of them), `writers` writes each
image's meshes (GLB, OBJ + MTL + texture), texture, overlay and its /reconstruct JSON,
`runner` spreads images over worker processes with a progress bar and sums up the run
(`summary`); videos go through `video`: hands tracked from frame to frame (`tracking`),
smoothed (`smoothing`), their textures accumulated over frames (`texture_memory`).
Conventions are the service's (OpenCV camera, pixels x right y down, UV v up).
"""
