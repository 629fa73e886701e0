"""Film 3D poses with the simulated rig: DeepLabCut-like 2D detections per camera."""

from __future__ import annotations

import numbers

import numpy as np
import pandas as pd
from sklearn.utils import Bunch

from sklift.datasets._motion import (
    MOTION_KEYPOINTS,
    _check_n_frames,
    _smoothstep,
    make_rodent_motion,
)
from sklift.datasets._rig import Rig, check_generator, make_rig
from sklift.utils import check_multiview, multiview_to_frame, to_pose_array

__all__ = ["coverage_report", "simulate_calibration_session", "simulate_session"]

# Body model.  The trunk is an ellipsoid on the keypoint cloud's principal axes (a robust fit,
# so a long tail does not inflate it), semi-axes ``_BODY_SCALE`` standard deviations, none
# shorter than ``_BODY_MIN_AXIS`` of the longest.  The legs fill a vertical elliptic cylinder
# from the floor to the trunk's centre, over the trunk's footprint shrunk to ``_LEGS_FOOTPRINT``.
# A keypoint inside the body is treated as a surface point of a concentric body
# ``_SELF_SHRINK`` times its own normalised radius.  A keypoint is occluded from a camera when
# its line of sight runs more than ``_OCCLUSION_MARGIN`` mm through the body.
_BODY_SCALE = 1.3
_BODY_MIN_AXIS = 0.2
_BODY_HUBER = 2.5  # Mahalanobis distance beyond which a keypoint's weight in the fit decreases
_LEGS_FOOTPRINT = 0.8
_SELF_SHRINK = 0.9
_OCCLUSION_MARGIN = 3.0  # mm

# Detector model (DeepLabCut-like).  A visible keypoint has a Gaussian error of ``noise_px`` and
# a likelihood near 1 that drops with the error.  It is "hard" (three times the error, likelihood
# 0.5 to 0.95) with a probability that combines, as independent causes:
# - ``_HARD_FRACTION``: any detection;
# - grazing: up to ``_HARD_GRAZING`` when the line of sight passes the body closer than about
#   ``_GRAZING_SCALE`` body sizes (legs and fur, which the body model leaves out, hide it in
#   part), not counting its last ``_NEAR_MM`` mm;
# - crowding: up to ``_HARD_CROWDED`` when another keypoint, ``_CROWD_DIST_MM`` or more away in
#   3D, projects within about ``_CROWD_SEP_MM`` of it (a left and a right paw seen from the side);
# - motion blur: up to ``_HARD_BLUR`` as the keypoint's speed rises through ``_BLUR_SPEED``
#   (mm/s; 1.35 to 3.35 mm of blur in a 10 ms exposure), in every camera at once.
# An occluded keypoint still gets a guess, ``_OCCLUDED_ERROR_PX`` off, likelihood mostly < 0.5.
_HARD_FRACTION = 0.03
_HARD_GRAZING = 0.4
_GRAZING_SCALE = 0.05
_NEAR_MM = 6.0
_HARD_CROWDED = 0.5
_CROWD_SEP_MM = 4.0
_CROWD_DIST_MM = 10.0
_HARD_BLUR = 0.8
_BLUR_SPEED = (135.0, 335.0)
_OCCLUDED_ERROR_PX = 15.0
_OUTLIER_JUMP_PX = (20.0, 60.0)


def _check_fraction(value, name):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not 0 <= value <= 1:
        raise ValueError(f"{name} must be a number in [0, 1], got {value!r}.")
    return float(value)


def _check_noise(value, name):
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not np.isfinite(value)
        or value < 0
    ):
        raise ValueError(f"{name} must be a non-negative number of px, got {value!r}.")
    return float(value)


def _check_rig(rig):
    if rig is None:
        return make_rig()
    if not isinstance(rig, Rig):
        raise ValueError(
            f"rig must be a sklift.datasets.Rig (see make_rig), got {type(rig).__name__}."
        )
    return rig


def _body_ellipsoids(poses):
    """Per-frame body ellipsoid fitted to the keypoint cloud.

    Parameters
    ----------
    poses : ndarray of shape (n_frames, n_keypoints, 3)
        NaN marks a missing keypoint.

    Returns
    -------
    center : ndarray of shape (n_frames, 3)
    axes : ndarray of shape (n_frames, 3, 3)
        Principal directions as columns.
    semi : ndarray of shape (n_frames, 3)
        Semi-axis lengths in mm; all zero (no body) where fewer than 4 keypoints are known.
    """
    valid = np.isfinite(poses).all(axis=-1)
    x = np.where(valid[..., None], poses, 0.0)
    weight = valid.astype(float)
    eye = np.eye(3)
    for _ in range(3):
        total = np.maximum(weight.sum(axis=1), 1e-12)
        center = np.einsum("fk,fki->fi", weight, x) / total[:, None]
        d = np.where(valid[..., None], x - center[:, None], 0.0)
        cov = np.einsum("fk,fki,fkj->fij", weight, d, d) / total[:, None, None]
        cov = cov + 1e-6 * (np.trace(cov, axis1=1, axis2=2)[:, None, None] + 1.0) * eye
        maha2 = np.einsum("fki,fij,fkj->fk", d, np.linalg.inv(cov), d)
        weight = valid * np.minimum(1.0, _BODY_HUBER**2 / np.maximum(maha2, 1e-12))
    eigval, axes = np.linalg.eigh(cov)
    semi = _BODY_SCALE * np.sqrt(np.maximum(eigval, 0.0))
    semi = np.maximum(semi, _BODY_MIN_AXIS * semi.max(axis=1, keepdims=True))
    semi[valid.sum(axis=1) < 4] = 0.0
    return center, axes, semi


def _line_of_sight(camera_center, poses, body):
    """How the body hides each keypoint from a camera.

    Parameters
    ----------
    camera_center : ndarray of shape (3,)
    poses : ndarray of shape (n_frames, n_keypoints, 3)
    body : tuple
        Output of :func:`_body_ellipsoids`.

    Returns
    -------
    depth : ndarray of shape (n_frames, n_keypoints)
        Length in mm of the line of sight inside the body (0 for a clear view, NaN keypoints).
    clearance : ndarray of shape (n_frames, n_keypoints)
        How far the line of sight, apart from its last ``_NEAR_MM`` mm before the keypoint,
        passes from the body, in units of the body's size (the normalised radius minus one;
        0 where it touches or enters the body, inf without a body).
    """
    center, axes, semi = body
    has_body = (semi > 0).all(axis=1)
    safe = np.where(has_body[:, None], semi, 1.0)
    # In the ellipsoid's frame, scaled to the unit sphere.
    c = np.einsum("fi,fij->fj", camera_center - center, axes) / safe
    q = np.einsum("fki,fij->fkj", poses - center[:, None], axes) / safe[:, None]
    # A keypoint inside the body (an inner marker of a rich skeleton, or one at the tip of the
    # ellipsoid) is a surface point of a smaller, concentric body: only that hides it.
    shrink = np.clip(_SELF_SHRINK * np.linalg.norm(q, axis=-1), 1e-3, 1.0)[..., None]
    q = q / shrink
    c = c[:, None] / shrink
    d = q - c
    a = np.einsum("fki,fki->fk", d, d)
    b = 2.0 * np.einsum("fki,fki->fk", c, d)
    cc = np.einsum("fki,fki->fk", c, c) - 1.0
    disc = b * b - 4.0 * a * cc
    length = np.linalg.norm(poses - camera_center, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        # Below the floor (the bottom camera looks through the glass) nothing hides anything.
        height = poses[..., 2] - camera_center[2]
        s_min = np.clip(-camera_center[2] / height, 0.0, 1.0) if camera_center[2] < 0 else 0.0
        root = np.sqrt(np.maximum(disc, 0.0))
        s_in = (-b - root) / (2.0 * a)
        s_out = (-b + root) / (2.0 * a)
        chord = np.clip(np.minimum(s_out, 1.0) - np.maximum(s_in, s_min), 0.0, None)
        depth = chord * length
        s_max = 1.0 - _NEAR_MM / length
        s_near = np.clip(-b / (2.0 * a), s_min, np.maximum(s_max, s_min))
        closest = np.sqrt(np.maximum(a * s_near**2 + b * s_near + cc + 1.0, 0.0))
    ok = has_body[:, None] & np.isfinite(depth)
    depth = np.where((disc > 0) & ok, depth, 0.0)
    depth = np.maximum(depth, _legs_depth(camera_center, poses, body, s_min, length))
    clearance = np.where(ok & (s_max > s_min), np.maximum(closest - 1.0, 0.0), np.inf)
    return depth, clearance


def _legs_depth(camera_center, poses, body, s_min, length):
    """Length (mm) of the line of sight through the legs, under the trunk.

    The legs fill a vertical elliptic cylinder from the floor up to the trunk's centre, over
    the trunk's footprint (its vertical shadow) shrunk to ``_LEGS_FOOTPRINT``.  As for the
    trunk, a keypoint inside that footprint only sees a smaller one through its own position.
    """
    center, axes, semi = body
    has_body = (semi > 0).all(axis=1)
    safe = np.where(has_body[:, None], semi, 1.0)
    M = np.einsum("fij,fj,fkj->fik", axes, 1.0 / safe**2, axes)
    Q = M[:, :2, :2] - M[:, :2, 2:] @ M[:, 2:, :2] / M[:, 2:, 2:]  # footprint ellipse
    Q = Q / _LEGS_FOOTPRINT**2
    top = center[:, 2]
    e_key = poses[..., :2] - center[:, None, :2]
    rho = np.sqrt(np.maximum(np.einsum("fki,fij,fkj->fk", e_key, Q, e_key), 0.0))
    under = poses[..., 2] < top[:, None]
    shrink = np.where(under, np.clip(_SELF_SHRINK * rho, 1e-3, 1.0), 1.0)
    Qk = Q[:, None] / (shrink**2)[..., None, None]  # (n_frames, n_keypoints, 2, 2)
    e = camera_center[:2] - center[:, None, :2]
    e = np.broadcast_to(e, poses.shape[:2] + (2,))
    D = poses - camera_center  # (n_frames, n_keypoints, 3)
    a = np.einsum("fki,fkij,fkj->fk", D[..., :2], Qk, D[..., :2])
    b = 2.0 * np.einsum("fki,fkij,fkj->fk", e, Qk, D[..., :2])
    cc = np.einsum("fki,fkij,fkj->fk", e, Qk, e) - 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        disc = b * b - 4.0 * a * cc
        root = np.sqrt(np.maximum(disc, 0.0))
        vertical = a < 1e-12
        lo = np.where(vertical, np.where(cc < 0, -np.inf, np.inf), (-b - root) / (2.0 * a))
        hi = np.where(vertical, np.where(cc < 0, np.inf, -np.inf), (-b + root) / (2.0 * a))
        lo = np.where(vertical | (disc > 0), lo, np.inf)
        # Heights between the floor and the top of the legs.
        dz = D[..., 2]
        z0 = -camera_center[2] / dz
        z1 = (top[:, None] - camera_center[2]) / dz
        flat = np.abs(dz) < 1e-12
        inside_flat = (camera_center[2] >= 0) & (camera_center[2] <= top[:, None])
        zlo = np.where(flat, np.where(inside_flat, -np.inf, np.inf), np.minimum(z0, z1))
        zhi = np.where(flat, np.where(inside_flat, np.inf, -np.inf), np.maximum(z0, z1))
        start = np.maximum(np.maximum(lo, zlo), s_min)
        stop = np.minimum(np.minimum(hi, zhi), 1.0)
        chord = np.clip(stop - start, 0.0, None) * length
    ok = has_body[:, None] & (top[:, None] > 0) & np.isfinite(chord)
    return np.where(ok, chord, 0.0)


def _mirror_index(keypoints):
    """Index of each keypoint's left/right partner (``-1`` where it has none)."""
    lower = [k.lower() for k in keypoints]
    lookup = {k: i for i, k in enumerate(lower)}

    def partner(name):
        for a, b in (("left", "right"), ("right", "left")):
            if a in name:
                return name.replace(a, b)
        for a, b in (("_l", "_r"), ("_r", "_l")):
            if name.endswith(a):
                return name[: -len(a)] + b
        for a, b in (("l_", "r_"), ("r_", "l_")):
            if name.startswith(a):
                return b + name[len(a) :]
        return None

    return np.array([lookup.get(partner(k), -1) for k in lower], dtype=int)


def _speed(poses):
    """Per-frame speed of each keypoint in mm/frame (central differences; 0 for one frame)."""
    if poses.shape[0] < 2:
        return np.zeros(poses.shape[:2])
    speed = np.linalg.norm(np.gradient(poses, axis=0), axis=-1)
    return np.where(np.isfinite(speed), speed, 0.0)


def _far_apart(poses):
    """``1 - exp(-(d / _CROWD_DIST_MM)^2)`` for the 3D distance ``d`` of each keypoint pair.

    Returns an array of shape (n_frames, n_keypoints, n_keypoints), 0 on the diagonal and for
    missing keypoints.
    """
    diff = poses[:, :, None] - poses[:, None]
    d2 = np.einsum("fijc,fijc->fij", diff, diff)
    far = -np.expm1(-d2 / _CROWD_DIST_MM**2)
    return np.where(np.isfinite(far), far, 0.0)


def _crowding(pixels, far, depth_cam, focal):
    """How much each keypoint is confused with another one that projects onto it.

    Two keypoints far apart in 3D that land on nearly the same pixel (a left and a right paw
    seen from the side) look alike to a detector.  ``far`` is :func:`_far_apart` of the poses.
    Returns an array of shape (n_frames, n_keypoints) in [0, 1]: 1 for an exact overlap with a
    keypoint far away in 3D.
    """
    diff = pixels[:, :, None] - pixels[:, None]
    sep2 = np.einsum("fijc,fijc->fij", diff, diff) * ((depth_cam / focal) ** 2)[..., None]
    confusion = np.exp(-sep2 / _CROWD_SEP_MM**2) * far
    confusion = np.where(np.isfinite(confusion), confusion, 0.0)
    return confusion.max(axis=-1, initial=0.0)


def _detect(rng, pixels, in_image, depth, p_hard, size, noise_px, outlier_fraction, mirror):
    """DeepLabCut-like detections of one camera.

    Parameters
    ----------
    pixels : ndarray of shape (n_frames, n_keypoints, 2)
        Noise-free projections.
    in_image : ndarray of shape (n_frames, n_keypoints), bool
    depth : ndarray of shape (n_frames, n_keypoints)
        Occlusion depth (mm) from :func:`_line_of_sight`.
    p_hard : ndarray of shape (n_frames, n_keypoints)
        Probability that a visible keypoint is hard to detect (grazing view, crowding).
    size : tuple (width, height)
    mirror : ndarray of shape (n_keypoints,) of int
        Left/right partner of each keypoint, -1 for none.

    Returns
    -------
    values : ndarray of shape (n_frames, n_keypoints, 3)
        x, y, likelihood; NaN, NaN, 0 outside the image.
    visible, outlier : ndarray of shape (n_frames, n_keypoints), bool
    """
    shape = in_image.shape
    visible = in_image & (depth <= _OCCLUSION_MARGIN)
    z = rng.standard_normal((*shape, 2))
    e2 = (z * z).sum(axis=-1)
    hard = rng.random(shape) < p_hard

    # Visible: small error, likelihood near one and lower with the error and with a grazing view.
    lik_vis = 1.0 - 0.006 * e2 - rng.exponential(0.006, shape)
    lik_vis -= 0.04 * depth / _OCCLUSION_MARGIN
    lik_hard = rng.uniform(0.5, 0.95, shape) - 0.02 * e2
    err_vis = noise_px * z * np.where(hard, 3.0, 1.0)[..., None]

    # Occluded: the detector still guesses, far off; shallow occlusions get higher likelihoods.
    excess = np.maximum(depth - _OCCLUSION_MARGIN, 0.0)
    shallow = np.exp(-excess / 4.0)
    lik_occ = rng.beta(1.5 + 3.0 * shallow, 4.0)
    err_occ = max(_OCCLUDED_ERROR_PX, 5.0 * noise_px) * rng.standard_normal((*shape, 2))

    lik = np.where(visible, np.where(hard, lik_hard, lik_vis), lik_occ)
    err = np.where(visible[..., None], err_vis, err_occ)
    xy = pixels + err

    # Confident outliers: a left/right swap or a jump of tens of px, with a high likelihood.
    outlier = in_image & (rng.random(shape) < outlier_fraction)
    if outlier.any():
        frames, kps = np.nonzero(outlier)
        partner = mirror[kps]
        swap = (partner >= 0) & (rng.random(frames.size) < 0.5)
        target = pixels[frames, np.maximum(partner, 0)]
        gap = np.linalg.norm(target - pixels[frames, kps], axis=-1)
        swap &= gap >= _OUTLIER_JUMP_PX[0]  # a swap with an overlapping partner is no error
        angle = rng.uniform(-np.pi, np.pi, frames.size)
        jump = rng.uniform(*_OUTLIER_JUMP_PX, frames.size)
        jumped = pixels[frames, kps] + jump[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)
        new = np.where(swap[:, None], target, jumped)
        new = new + noise_px * rng.standard_normal((frames.size, 2))
        xy[frames, kps] = new
        lik[frames, kps] = rng.uniform(0.96, 1.0, frames.size)

    width, height = size
    xy[..., 0] = np.clip(xy[..., 0], 0.0, width - 1.0)  # a detector answers inside its image
    xy[..., 1] = np.clip(xy[..., 1], 0.0, height - 1.0)
    values = np.concatenate([xy, np.clip(lik, 0.0, 1.0)[..., None]], axis=-1)
    values[~in_image] = (np.nan, np.nan, 0.0)
    return values, visible, outlier


def _film(rig, poses, rng, noise_px, outlier_fraction, keypoints, occlusion=None):
    """Project poses into every camera of the rig and detect them.

    Parameters
    ----------
    poses : ndarray of shape (n_frames, n_keypoints, 3)
    occlusion : callable, default=None
        ``occlusion(camera_index) -> (depth, p_hard)``, both (n_frames, n_keypoints), replaces
        the body model, blur and crowding (used for the calibration object).

    Returns
    -------
    pixels : ndarray of shape (n_frames, n_cameras, n_keypoints, 2)
    values : ndarray of shape (n_frames, n_cameras, n_keypoints, 3)
    visible, outlier : ndarray of shape (n_frames, n_cameras, n_keypoints), bool
    """
    n_frames, n_kp, _ = poses.shape
    n_cams = len(rig)
    mirror = _mirror_index(keypoints)
    pixels = np.empty((n_frames, n_cams, n_kp, 2))
    values = np.empty((n_frames, n_cams, n_kp, 3))
    visible = np.empty((n_frames, n_cams, n_kp), dtype=bool)
    outlier = np.empty((n_frames, n_cams, n_kp), dtype=bool)
    finite = np.isfinite(poses).all(axis=-1)
    if occlusion is None:
        body = _body_ellipsoids(poses)
        # Motion blur: a fast keypoint is hard to detect in every camera at once.
        speed = _speed(poses) * rig.fps
        blur = _smoothstep((speed - _BLUR_SPEED[0]) / (_BLUR_SPEED[1] - _BLUR_SPEED[0]))
        far = _far_apart(poses)
    for i, cam in enumerate(rig):
        depth_cam = cam.to_camera_frame(poses)[..., 2]
        proj = cam.project(poses)
        proj[~(depth_cam > 0)] = np.nan
        width, height = cam.size if cam.size is not None else (np.inf, np.inf)
        in_image = (
            finite
            & (depth_cam > 0)
            & (proj[..., 0] >= 0)
            & (proj[..., 0] <= width - 1)
            & (proj[..., 1] >= 0)
            & (proj[..., 1] <= height - 1)
        )
        if occlusion is None:
            depth, clearance = _line_of_sight(cam.center, poses, body)
            seen = np.where(in_image[..., None], proj, np.nan)
            crowd = _crowding(seen, far, depth_cam, cam.K[0, 0])
            p_hard = 1.0 - (
                (1.0 - _HARD_FRACTION)
                * (1.0 - _HARD_GRAZING * np.exp(-clearance / _GRAZING_SCALE))
                * (1.0 - _HARD_CROWDED * crowd)
                * (1.0 - _HARD_BLUR * blur)
            )
        else:
            depth, p_hard = occlusion(i)
        values[:, i], visible[:, i], outlier[:, i] = _detect(
            rng, proj, in_image, depth, p_hard, (width, height), noise_px, outlier_fraction, mirror
        )
        pixels[:, i] = proj
    return pixels, values, visible, outlier


def simulate_session(
    poses3d=None,
    rig=None,
    *,
    keypoints=None,
    n_frames=1000,
    noise_px=1.0,
    outlier_fraction=0.005,
    random_state=None,
):
    """Film a mouse with the five-camera rig: DeepLabCut-like detections in every camera.

    Each camera projects the 3D poses with its pinhole and distortion model (``pixels``); a
    detector model then does what real 2D keypoint detectors do, vectorised over frames and
    keypoints:

    - **Self-occlusion.**  The body is modelled per frame from the keypoint cloud alone, so any
      keypoint set works: the trunk is an ellipsoid on the cloud's principal axes (1.3 robust
      standard deviations; a long tail does not inflate it) and the legs fill the space under
      it, from the floor to the trunk's centre, over 80 % of its footprint.  A keypoint whose
      line of sight runs more than 3 mm through the body is occluded (``visible`` is False);
      a keypoint inside the body (an inner marker) only sees a smaller, concentric body through
      its own position.  Below the floor nothing hides anything: the bottom camera looks
      through the glass (refraction ignored) and sees the paws, the side cameras do not see a
      paw behind the body.
    - **Visible keypoints** get Gaussian pixel noise (``noise_px`` per coordinate) and a
      likelihood near 1 that drops with the error.  Some are hard to detect (three times the
      error, likelihood 0.5 to 0.95): 3 % of all, more where the line of sight grazes the
      body, where a keypoint far away in 3D projects onto the same pixels (a left and a right
      paw seen from the side), and for fast keypoints (motion blur above about 135 mm/s, in
      every camera at once, e.g. a paw in swing).
    - **Occluded keypoints** still get a guess, about 15 px off, with a likelihood mostly below
      0.5, higher for shallow occlusions.
    - **Confident outliers** (a fraction ``outlier_fraction`` of the detections in the image): a
      left/right swap with the keypoint's mirror partner (names with ``left``/``right``,
      ``_L``/``_R``, ``L_``/``R_``), or a jump of 20 to 60 px, with a likelihood above 0.96.
    - Keypoints outside an image, behind a camera or missing (NaN) are NaN with likelihood 0.

    With the default rig and motion, 12 to 16 % of frames have a keypoint that no side camera
    detects reliably (likelihood above 0.95; the paper reports 14 %), and the bottom camera
    detects about 80 % of the keypoints reliably.  :func:`coverage_report` measures both.

    Parameters
    ----------
    poses3d : array-like of shape (n_frames, n_keypoints, 3) or (n_frames, n_keypoints * 3), \
default=None
        Ground-truth 3D poses in mm, world frame of the rig (``z`` up, floor at ``z = 0``);
        NaN marks a missing keypoint.  ``None`` simulates
        ``make_rodent_motion(n_frames, fps=rig.fps, arena_radius=rig.arena_radius)``.
    rig : Rig, default=None
        The cameras; ``None`` uses :func:`make_rig` ``()``.
    keypoints : sequence of str, default=None
        Keypoint names, one per keypoint of ``poses3d`` (default ``kp0, kp1, ...``).  With
        ``poses3d=None``, a subset of the simulated keypoints to keep.
    n_frames : int, default=1000
        Number of frames to simulate when ``poses3d`` is None (ignored otherwise).
    noise_px : float, default=1.0
        Standard deviation of the detection error of visible keypoints, px per coordinate.
    outlier_fraction : float, default=0.005
        Probability that a detection in the image is a confident outlier.
    random_state : None, int, RandomState or Generator, default=None
        Seeds the motion (when simulated) and the detector noise.

    Returns
    -------
    session : :class:`~sklearn.utils.Bunch`
        - ``detections`` : DataFrame of shape (n_frames, n_cameras * n_keypoints * 3), columns
          MultiIndex ``(camera, keypoint, coord)``, coord in ``x, y, likelihood``.
        - ``poses`` : ndarray of shape (n_frames, n_keypoints, 3), the ground truth in mm.
        - ``pixels`` : ndarray of shape (n_frames, n_cameras, n_keypoints, 2), noise-free
          projections (NaN behind a camera; may lie outside the image).
        - ``visible`` : ndarray of shape (n_frames, n_cameras, n_keypoints), bool: in the image
          and not occluded.
        - ``outliers`` : ndarray of shape (n_frames, n_cameras, n_keypoints), bool: confident
          outliers.
        - ``keypoints``, ``camera_names`` : lists of str; ``rig`` : Rig; ``fps`` : float.
        - ``behaviour`` : ndarray of shape (n_frames,) of str, when the motion was simulated.

    See Also
    --------
    make_rig : The default rig.
    make_rodent_motion : The default motion.
    coverage_report : How often the side cameras see each keypoint reliably.
    simulate_calibration_session : The height-calibration recording for the same rig.

    Examples
    --------
    >>> from sklift.datasets import simulate_session
    >>> session = simulate_session(n_frames=100, random_state=0)
    >>> session.detections.shape
    (100, 120)
    >>> session.detections.columns[:3].tolist()
    [('bottom', 'nose', 'x'), ('bottom', 'nose', 'y'), ('bottom', 'nose', 'likelihood')]
    >>> session.pixels.shape, session.visible.shape
    ((100, 5, 8, 2), (100, 5, 8))

    Real poses (origin: github.com/talmolab/stac-mjx, tests/data/test_mouse_mocap_3600_frames.h5,
    BSD-3-Clause):

    >>> from sklift.datasets import load_mouse3d
    >>> mouse = load_mouse3d()
    >>> real = simulate_session(mouse.poses[:50], keypoints=mouse.keypoints, random_state=0)
    >>> real.detections["side1"]["Nose"].shape
    (50, 3)
    """
    rig = _check_rig(rig)
    n_frames = _check_n_frames(n_frames)
    noise_px = _check_noise(noise_px, "noise_px")
    outlier_fraction = _check_fraction(outlier_fraction, "outlier_fraction")
    rng = check_generator(random_state)
    behaviour = None
    if poses3d is None:
        motion = make_rodent_motion(
            n_frames, fps=rig.fps, arena_radius=rig.arena_radius, random_state=rng
        )
        poses, names, behaviour = motion.poses, motion.keypoints, motion.behaviour
        if keypoints is not None:
            keep = _subset(keypoints, names)
            poses, names = poses[:, keep], [names[i] for i in keep]
    else:
        poses, names = _check_poses(poses3d, keypoints)
    pixels, values, visible, outlier = _film(rig, poses, rng, noise_px, outlier_fraction, names)
    session = Bunch(
        detections=multiview_to_frame(values, rig.camera_names, names),
        poses=poses,
        pixels=pixels,
        visible=visible,
        outliers=outlier,
        keypoints=list(names),
        camera_names=list(rig.camera_names),
        rig=rig,
        fps=rig.fps,
    )
    if behaviour is not None:
        session.behaviour = behaviour
    return session


def _subset(keypoints, names):
    keypoints = [keypoints] if isinstance(keypoints, str) else [str(k) for k in keypoints]
    unknown = [k for k in keypoints if k not in names]
    if unknown or not keypoints:
        raise ValueError(
            f"With poses3d=None, keypoints must be a non-empty subset of the simulated keypoints "
            f"{list(MOTION_KEYPOINTS)}; got unknown names {unknown or keypoints}."
        )
    return [names.index(k) for k in keypoints]


def _check_poses(poses3d, keypoints):
    arr = np.asarray(poses3d)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"poses3d must be numeric 3D poses in mm, got dtype {arr.dtype}.")
    if arr.ndim not in (2, 3):
        raise ValueError(
            "poses3d must have shape (n_frames, n_keypoints, 3) or (n_frames, n_keypoints * 3), "
            f"got an array of shape {arr.shape}."
        )
    poses = np.array(to_pose_array(arr, 3), dtype=float)  # a copy: never modify user input
    if poses.shape[0] < 1 or poses.shape[1] < 1:
        raise ValueError(f"poses3d must have at least one frame and keypoint, got {poses.shape}.")
    if np.isinf(poses).any():
        raise ValueError("poses3d contains inf; use NaN for missing keypoints.")
    n_kp = poses.shape[1]
    if keypoints is None:
        names = [f"kp{i}" for i in range(n_kp)]
    else:
        names = [keypoints] if isinstance(keypoints, str) else [str(k) for k in keypoints]
        if len(names) != n_kp:
            raise ValueError(
                f"Got {len(names)} keypoint names for poses3d with {n_kp} keypoints (shape "
                f"{poses.shape})."
            )
        if len(set(names)) != len(names):
            raise ValueError(f"Keypoint names must be unique, got {names}.")
    return poses, names


def _side_cameras(cameras, side_cameras):
    if side_cameras is None:
        side = [c for c in cameras if c.startswith("side")]
        if not side:
            side = [c for c in cameras if c != "bottom"]
    else:
        side = [side_cameras] if isinstance(side_cameras, str) else [str(c) for c in side_cameras]
        unknown = [c for c in side if c not in cameras]
        if unknown:
            raise ValueError(f"Unknown side camera(s) {unknown}; cameras are {cameras}.")
    if not side:
        raise ValueError(f"No side cameras among {cameras}; pass side_cameras.")
    return side


def coverage_report(session, *, threshold=0.95, side_cameras=None):
    """How often each camera, and any side camera, detects each keypoint reliably.

    A detection is reliable when its likelihood exceeds ``threshold``; the paper's orthogonal
    triangulation takes ``x, y`` from the bottom camera and ``z`` from any side camera with a
    reliable detection (``p > 0.95``), and reports that in 86 % of its frames every body part
    had one.

    Parameters
    ----------
    session : Bunch, DataFrame or array-like of shape (n_frames, n_cameras, n_keypoints, 3)
        The output of :func:`simulate_session` (its ``detections`` are used), or multi-view
        detections with a ``(camera, keypoint, coord)`` column MultiIndex (real DeepLabCut data
        too).
    threshold : float, default=0.95
        Likelihood above which a detection counts as reliable.
    side_cameras : sequence of str, default=None
        Cameras that provide the height; default: those whose name starts with ``"side"``, or
        else all but ``"bottom"``.

    Returns
    -------
    report : DataFrame of shape (n_keypoints + 1, n_cameras + 1)
        Index: the keypoints and ``"(all)"``; columns: the cameras and ``"any_side"``.  Entry
        ``(keypoint, camera)``: the fraction of frames in which that camera detects that
        keypoint reliably; ``any_side``: in which at least one side camera does.  Row
        ``"(all)"``: the fraction of frames in which the camera (or, for ``any_side``, some side
        camera) detects every keypoint reliably, so ``1 - report.loc["(all)", "any_side"]`` is
        the fraction of frames with a keypoint that no side camera covers (the paper's 14 %).

    See Also
    --------
    simulate_session : Simulated detections to measure.

    Examples
    --------
    >>> from sklift.datasets import coverage_report, simulate_session
    >>> session = simulate_session(n_frames=200, random_state=0)
    >>> report = coverage_report(session)
    >>> report.columns.tolist()
    ['bottom', 'side1', 'side2', 'side3', 'side4', 'any_side']
    >>> report.index[-1]
    '(all)'
    >>> bool(0 <= report.loc["(all)", "any_side"] <= report["any_side"].min())
    True
    """
    if isinstance(session, Bunch) or (isinstance(session, dict) and "detections" in session):
        session = session["detections"]
    if isinstance(threshold, bool) or not isinstance(threshold, numbers.Real):
        raise ValueError(f"threshold must be a number in [0, 1], got {threshold!r}.")
    threshold = _check_fraction(threshold, "threshold")
    values, cameras, keypoints = check_multiview(session)
    side = _side_cameras(cameras, side_cameras)
    reliable = values[..., 2] > threshold  # (n_frames, n_cameras, n_keypoints)
    side_idx = [cameras.index(c) for c in side]
    any_side = reliable[:, side_idx].any(axis=1)  # (n_frames, n_keypoints)
    per_kp = np.concatenate([reliable.mean(axis=0).T, any_side.mean(axis=0)[:, None]], axis=1)
    every = np.append(reliable.all(axis=2).mean(axis=0), any_side.all(axis=1).mean())
    report = pd.DataFrame(
        np.vstack([per_kp, every]),
        index=pd.Index([*keypoints, "(all)"], name="keypoint"),
        columns=pd.Index([*cameras, "any_side"], name="camera"),
    )
    return report


def simulate_calibration_session(
    rig=None, *, n_positions=60, heights=(10.0, 40.0, 70.0), noise_px=0.5, random_state=None
):
    """Simulate the paper's height calibration: a marked cylinder moved over the arena floor.

    A vertical cylinder stands at ``n_positions`` random places on the floor (uniform over the
    arena, its base at least 25 mm from the wall).  It carries ring markers at known
    ``heights``; every side camera sees each ring's centre on the cylinder's axis.  The bottom
    camera sees the centre of the cylinder's base through the glass floor (refraction ignored);
    the base is hidden from the side cameras (inside the cylinder) and the markers from the
    bottom camera (above the base), so those detections are the detector's low-likelihood
    guesses, as in :func:`simulate_session`.  The floor also carries a grid of marks, 50 mm
    apart, that the bottom camera detects, for a floor homography.

    Parameters
    ----------
    rig : Rig, default=None
        The cameras; ``None`` uses :func:`make_rig` ``()``.  The floor marks are detected by the
        camera named ``"bottom"`` (or the first camera).
    n_positions : int, default=60
        Number of cylinder positions (one frame each).
    heights : array-like of shape (n_markers,), default=(10.0, 40.0, 70.0)
        Marker heights above the floor in mm, positive.
    noise_px : float, default=0.5
        Standard deviation of the detection error, px per coordinate.
    random_state : None, int, RandomState or Generator, default=None
        Seeds the positions and the detector noise.

    Returns
    -------
    calibration : :class:`~sklearn.utils.Bunch`
        - ``detections`` : DataFrame of shape (n_positions, n_cameras * (1 + n_markers) * 3),
          columns ``(camera, keypoint, coord)``, keypoints ``base, marker_0, marker_1, ...``.
        - ``positions`` : ndarray of shape (n_positions, 2), the cylinder's floor ``x, y`` in mm.
        - ``heights`` : ndarray of shape (n_markers,).
        - ``points3d`` : ndarray of shape (n_positions, 1 + n_markers, 3), the true 3D points.
        - ``pixels`` : ndarray of shape (n_positions, n_cameras, 1 + n_markers, 2), noise-free.
        - ``visible`` : ndarray of shape (n_positions, n_cameras, 1 + n_markers), bool.
        - ``floor_points`` : ndarray of shape (n_marks, 3), floor marks (``z = 0``) in mm.
        - ``floor_pixels`` : ndarray of shape (n_marks, 2), their detected bottom-camera pixels.
        - ``rig``, ``camera_names``, ``keypoints``.

    See Also
    --------
    simulate_session : Detections of a moving mouse in the same rig.
    make_rig : The default rig.

    Examples
    --------
    >>> from sklift.datasets import simulate_calibration_session
    >>> calib = simulate_calibration_session(n_positions=20, random_state=0)
    >>> calib.keypoints
    ['base', 'marker_0', 'marker_1', 'marker_2']
    >>> calib.points3d.shape, calib.positions.shape
    ((20, 4, 3), (20, 2))
    >>> calib.floor_points.shape[1], calib.floor_pixels.shape[1]
    (3, 2)
    >>> bool((calib.detections["side1"]["marker_2"]["likelihood"] > 0.5).all())
    True
    """
    rig = _check_rig(rig)
    if (
        isinstance(n_positions, bool)
        or not isinstance(n_positions, numbers.Integral)
        or n_positions < 1
    ):
        raise ValueError(f"n_positions must be an integer >= 1, got {n_positions!r}.")
    n_positions = int(n_positions)
    noise_px = _check_noise(noise_px, "noise_px")
    h = np.asarray(heights, dtype=float) if np.ndim(heights) else np.asarray([heights], float)
    if h.ndim != 1 or h.size < 1 or not np.isfinite(h).all() or (h <= 0).any():
        raise ValueError(
            f"heights must be a 1D sequence of positive marker heights in mm, got {heights!r}."
        )
    if np.unique(h).size != h.size:
        raise ValueError(f"Marker heights must be distinct, got {h.tolist()}.")
    rng = check_generator(random_state)
    reach = max(rig.arena_radius - 25.0, 0.0)
    radius = reach * np.sqrt(rng.uniform(0.0, 1.0, n_positions))
    angle = rng.uniform(-np.pi, np.pi, n_positions)
    positions = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    n_kp = 1 + h.size
    points = np.zeros((n_positions, n_kp, 3))
    points[..., :2] = positions[:, None]
    points[:, 1:, 2] = h
    keypoints = ["base", *(f"marker_{i}" for i in range(h.size))]
    names = list(rig.camera_names)
    bottom = names.index("bottom") if "bottom" in names else 0
    hidden = 20.0  # mm of cylinder in front of a hidden point, far beyond the margin

    def occlusion(i):
        depth = np.zeros((n_positions, n_kp))
        if i == bottom:
            depth[:, 1:] = hidden
        else:
            depth[:, 0] = hidden
        return depth, np.full((n_positions, n_kp), _HARD_FRACTION)

    pixels, values, visible, _ = _film(rig, points, rng, noise_px, 0.0, keypoints, occlusion)
    spacing = 50.0
    grid = np.arange(
        -np.floor(rig.arena_radius / spacing), np.floor(rig.arena_radius / spacing) + 1
    )
    gx, gy = np.meshgrid(grid * spacing, grid * spacing, indexing="ij")
    marks = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
    marks = marks[np.hypot(marks[:, 0], marks[:, 1]) <= rig.arena_radius - 10.0]
    floor_pixels = rig[bottom].project(marks) + noise_px * rng.standard_normal((len(marks), 2))
    return Bunch(
        detections=multiview_to_frame(values, names, keypoints),
        positions=positions,
        heights=h,
        points3d=points,
        pixels=pixels,
        visible=visible,
        floor_points=marks,
        floor_pixels=floor_pixels,
        rig=rig,
        camera_names=names,
        keypoints=keypoints,
    )
