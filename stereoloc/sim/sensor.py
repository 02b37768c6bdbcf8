"""The sensor model: linear radiance -> the 8-bit BGR image a camera delivers.

Per-camera gain, black offset, white balance and vignetting (:class:`SensorModel`), shot and
read noise (from the light level), clipping, optional Bayer mosaic + demosaicing, gamma,
dithered quantisation, optional lens blur and JPEG.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .raycast import normalised_grid

__all__ = ["SensorModel", "SENSOR_LEFT", "SENSOR_RIGHT", "downsample", "expose", "motion_kernel"]

F32 = np.float32


@dataclass(frozen=True)
class SensorModel:
    """Per-camera response differences: gain, black offset (fraction of full scale), white
    balance (R, G, B multipliers) and vignetting (relative fall-off at the image corner)."""

    gain: float = 1.0
    offset: float = 0.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    vignetting: float = 0.25
    gamma: float = 2.2


SENSOR_LEFT = SensorModel(1.0, 0.0, (1.0, 1.0, 1.0), 0.25)
SENSOR_RIGHT = SensorModel(1.06, 0.012, (0.97, 1.0, 1.04), 0.32)


def downsample(radiance: np.ndarray, ss: int) -> np.ndarray:
    """Average ss x ss samples per pixel (area integration in linear radiance)."""
    if ss == 1:
        return radiance
    Hs, Ws = radiance.shape[:2]
    return radiance.reshape(Hs // ss, ss, Ws // ss, ss, 3).mean(axis=(1, 3), dtype=np.float32)


def motion_kernel(length_px: float, angle_deg: float) -> np.ndarray:
    """Normalised line kernel (k, k) float32 of a straight motion ``length_px`` long."""
    import cv2

    k = int(np.ceil(length_px)) | 1
    k = max(k, 3)
    ker = np.zeros((k * 8, k * 8), np.float32)
    c = (k * 8 - 1) / 2.0
    a = np.radians(angle_deg)
    h = 4.0 * length_px
    p0 = (int(round((c - h * np.cos(a)) * 16)), int(round((c - h * np.sin(a)) * 16)))
    p1 = (int(round((c + h * np.cos(a)) * 16)), int(round((c + h * np.sin(a)) * 16)))
    cv2.line(ker, p0, p1, 1.0, thickness=1, lineType=cv2.LINE_AA, shift=4)
    ker = cv2.resize(ker, (k, k), interpolation=cv2.INTER_AREA)
    return ker / ker.sum()


def _bayer_round_trip(sig: np.ndarray) -> np.ndarray:
    """Keep one colour per photosite (RGGB mosaic), then demosaic bilinearly as a camera's
    ISP does: colour fringes at edges and a little loss of resolution."""
    import cv2

    H, W = sig.shape[:2]
    raw = np.empty((H, W), np.uint16)
    q = np.clip(sig * 65535.0 + 0.5, 0, 65535).astype(np.uint16)
    raw[0::2, 0::2] = q[0::2, 0::2, 0]
    raw[0::2, 1::2] = q[0::2, 1::2, 1]
    raw[1::2, 0::2] = q[1::2, 0::2, 1]
    raw[1::2, 1::2] = q[1::2, 1::2, 2]
    code = getattr(cv2, "COLOR_BayerRGGB2RGB", cv2.COLOR_BayerBG2RGB)
    return cv2.demosaicing(raw, code).astype(F32) / F32(65535.0)


def expose(radiance: np.ndarray, cam, sensor: SensorModel, light: LightPreset, *, rng, noise: bool,
           blur: float = 0.0, jpeg_quality: int | None = None, exposure_scale: float = 1.0,
           bayer: bool = False, motion_px: float = 0.0, motion_angle_deg: float = 0.0,
           noise_scale: float = 1.0) -> np.ndarray:
    """Linear RGB radiance (H, W, 3) -> 8-bit BGR image as the camera delivers it.

    Order: lens blur (Gaussian, sigma ``blur`` px), motion blur (a line ``motion_px`` long at
    ``motion_angle_deg`` from the image rows), vignetting, exposure and white balance, shot +
    read noise (standard deviations times ``noise_scale``), black offset, clipping, optional
    Bayer mosaic + demosaicing, gamma, dithered 8-bit quantisation, JPEG."""
    import cv2

    img = radiance.astype(F32, copy=True)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), sigmaX=float(blur), borderType=cv2.BORDER_REPLICATE)
    if motion_px > 0:
        img = cv2.filter2D(img, -1, motion_kernel(motion_px, motion_angle_deg), borderType=cv2.BORDER_REPLICATE)
    xy = normalised_grid(cam, 1)
    r2 = xy[..., 0] ** 2 + xy[..., 1] ** 2
    r2 = r2 / r2.max()
    img *= (F32(1.0) - F32(sensor.vignetting) * r2)[..., None]
    gain = np.asarray(sensor.white_balance, F32) * F32(sensor.gain * light.exposure * exposure_scale)
    sig = img * gain
    if noise:
        var = np.maximum(sig, 0) * F32(light.shot_noise) + F32(light.read_noise ** 2)
        if noise_scale != 1.0:
            var = var * F32(noise_scale ** 2)
        sig = sig + np.sqrt(var) * rng.standard_normal(sig.shape, dtype=F32)
    sig = sig + F32(sensor.offset)
    sig = np.clip(sig, 0.0, 1.0)
    if bayer:
        sig = _bayer_round_trip(sig)
    out = np.power(sig, F32(1.0 / sensor.gamma)) * F32(255.0)
    if noise:
        out = out + rng.uniform(-0.5, 0.5, out.shape).astype(F32)     # dither before quantising
    out = np.clip(np.rint(out), 0, 255).astype(np.uint8)[..., ::-1]
    out = np.ascontiguousarray(out)
    if jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return out
