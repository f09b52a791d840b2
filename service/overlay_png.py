"""The HTTP door's overlap of encoding with computing: the /reconstruct overlay's PNG is
deflated piece by piece while the pipeline still works on the hands (`OverlayPNG`).

The core's PNG writer (`handtex.runtime.encode.PendingPNG`) deflates rows on its own pool;
this module decides which rows are final when: the photo's rows away from the hands once
the hands are found, the rows the meshes miss once every mesh is placed, the rest after
drawing. The batch door writes files and needs none of it.
"""

from __future__ import annotations

import numpy as np

from handtex.runtime.encode import PendingPNG
from handtex.runtime.pipeline import HandsResult, Pipeline, RenderView


class OverlayPNG:
    """The /reconstruct overlay's PNG, encoded between the core's steps
    (`service.reconstruct`): the photo's rows away from the hands deflate once the hands are
    found (`found`; a guess, `Pipeline.expected_rows`, while the fit leaves a core free),
    those the meshes miss once every mesh is rendered (`placed`, beside the completer), and
    the rows they are drawn on after drawing (`pending`)."""

    def __init__(self, image_size: tuple[int, int]) -> None:
        self._image_size = image_size  # (W, H) of the photo
        self._png: PendingPNG | None = None
        self._hands = 0
        self._views: list[RenderView] = []

    def found(self, hands: list, small: np.ndarray) -> None:
        """After `find_hands`: the hands found and the render-scale photo the overlay is drawn
        on."""
        rows = Pipeline.expected_rows(hands, self._image_size, len(small))
        self._png, self._hands = PendingPNG(small, later=rows), len(hands)

    def placed(self, view: RenderView) -> None:
        """After `render`: one hand's mesh is in place; with the last one, the rows are known."""
        self._views.append(view)
        if self._png is not None and len(self._views) == self._hands:
            self._png.narrow(Pipeline.drawn_rows(self._views))

    def pending(self, result: HandsResult) -> PendingPNG | None:
        """The overlay's PNG once `result.overlay` is drawn (None without an overlay)."""
        if result.overlay is None:
            return None
        if self._png is None:  # no hand was found: the photo itself
            return PendingPNG(result.overlay)
        drawn = Pipeline.drawn_rows([rec.view for rec in result.hands])
        return self._png.finish(result.overlay, changed=drawn)
