"""Real-photo hand front end: MediaPipe's palm detector and hand landmark network, numpy only.

The networks are plain callables (the service and the benchmark wrap onnxruntime sessions),
so this package imports without torch and without onnxruntime. Modules, one job each:
`anchors` (SSD anchors), `palm` (letterbox and box/keypoint decoding), `nms` (weighted
NMS), `roi` (rotated hand rects and their crops), `landmarks` (crop -> image outputs) and
`pipeline` (the two-pass glue, `HandFrontEnd`). Image pixels as everywhere in handtex:
x right, y down, origin at the top-left corner, pixel centres at +0.5.
"""
