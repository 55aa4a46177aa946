"""Interval photos of a multirotor tour: the camera's timer firing along the legs between views.

Where they fall on a leg and how they turn is :func:`fisherview.multirotor.interval_photos`
(world frame, compass headings, gimbal pitch degrees). :class:`IntervalPhotos` gives a
leg's photos and commits them to a utility during the selection
(:func:`fisherview.planners.tour.select_views`); :func:`flight_images` lays out every image
of the final routes (views and interval photos, in flight order, with their times). No I/O.
"""

from __future__ import annotations

import numpy as np

from ..multirotor import interval_photos, world_from_camera_gimbal

__all__ = ["IntervalPhotos", "flight_images", "image_indices"]


class IntervalPhotos:
    """The interval photos (:func:`~fisherview.multirotor.interval_photos`) of the legs
    between candidates ``P`` (headings, gimbal pitches) every ``interval_s`` seconds, and
    their observations in ``imap``; :meth:`commit` adds a leg's photos to a utility."""

    def __init__(self, imap, legs, heading, pitch, interval_s: float):
        self.imap, self.legs, self.interval_s = imap, legs, float(interval_s)
        self.heading, self.pitch = np.asarray(heading, dtype=np.float64), np.asarray(pitch, dtype=np.float64)

    def of_leg(self, a: int, b: int):
        """Positions (k, 3), rotations (k, 3, 3), headings, pitches and seconds after leaving ``a``."""
        P, h, p, t = interval_photos(self.legs.vehicle, self.legs.P[a], self.legs.P[b], self.heading[a],
                                     self.heading[b], self.pitch[a], self.pitch[b], self.interval_s)
        R = np.stack([world_from_camera_gimbal(x, y) for x, y in zip(h, p)]) if len(t) else np.zeros((0, 3, 3))
        return P, R, h, p, t

    def commit(self, utility, gains, a: int, b: int, avail) -> int:
        """Commit the photos of leg ``a`` -> ``b`` to ``utility``; the candidates sharing a
        cell with them get their gains recomputed. Returns how many photos."""
        P, R, _, _, t = self.of_leg(a, b)
        if not len(t):
            return 0
        eo = self.imap.observations((P, R))
        utility.commit(eo, np.arange(len(t)))
        gains.touched(eo.cells, avail)
        return len(t)


def flight_images(legs, routes, capture_s: float, photos: IntervalPhotos | None = None):
    """Every image of the batteries ``routes`` (candidate indices in flight order), in
    flight order: per battery a list of ``(index, t, kind)``, ``t`` the seconds since the
    battery's take-off when the image is taken (a view: its arrival; it departs
    ``capture_s`` later) and ``kind`` ``"view"`` or ``"interval"``. Interval photos get the
    indices ``len(legs.P) + j``, j indexing the returned arrays: positions (m, 3),
    rotations (m, 3, 3), headings (m,) and pitches (m,)."""
    n, images = len(legs.P), []
    xP, xR, xh, xp = [], [], [], []
    for route in routes:
        out, t = [], float(legs.out_s[route[0]]) if len(route) else 0.0
        for k, c in enumerate(route):
            if k:
                a = route[k - 1]
                if photos is not None:
                    P, R, h, p, tt = photos.of_leg(a, c)
                    for j in range(len(tt)):
                        out.append((n + len(xP), t + float(tt[j]), "interval"))
                        xP.append(P[j]), xR.append(R[j]), xh.append(h[j]), xp.append(p[j])
                t += float(legs.from_view(a)[c])
            out.append((int(c), t, "view"))
            t += capture_s
        images.append(out)
    return (images, np.array(xP).reshape(-1, 3), np.array(xR).reshape(-1, 3, 3), np.array(xh, dtype=np.float64),
            np.array(xp, dtype=np.float64))


def image_indices(images) -> list[int]:
    """The pose indices of :func:`flight_images`' ``images``, in flight order."""
    return [c for battery in images for c, _, _ in battery]
