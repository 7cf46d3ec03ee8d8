"""PSNR / SSIM / LPIPS against analytic answers, scikit-image / scipy references and PyTorch ``lpips``."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from sapling_jax.eval.image_metrics import Lpips, box_from_mask, load_lpips_params, psnr, ssim

try:
    from tests.conftest import real_path
except ImportError:  # pytest run with tests/ as rootdir
    from conftest import real_path


def fern(i: int = 0) -> np.ndarray:
    import imageio.v3 as iio

    files = sorted(real_path("llff_fern", "images_8").glob("*.png"))
    return iio.imread(files[i])[..., :3].astype(np.float32) / 255.0


def ssim_scipy(x: np.ndarray, y: np.ndarray) -> float:
    """Independent reference: full-image Gaussian filtering (scipy, truncate 3.5σ → 11 taps), border cropped."""
    x, y = x.astype(np.float64), y.astype(np.float64)
    f = lambda a: gaussian_filter(a, sigma=(1.5, 1.5, 0), truncate=3.5, mode="reflect")  # noqa: E731
    mx, my = f(x), f(y)
    vx, vy, cxy = f(x * x) - mx**2, f(y * y) - my**2, f(x * y) - mx * my
    c1, c2 = 0.01**2, 0.03**2
    s = (2 * mx * my + c1) * (2 * cxy + c2) / ((mx**2 + my**2 + c1) * (vx + vy + c2))
    return float(s[5:-5, 5:-5].mean())


def test_psnr_analytic_and_mask():
    ref = np.full((20, 30, 3), 0.5)
    img = ref + 0.1
    assert psnr(img, ref) == pytest.approx(20.0, abs=1e-9)  # MSE 0.01
    img2 = ref.copy()
    img2[:, :10] += 0.01  # only the left third differs by 0.01
    mask = np.zeros((20, 30), bool)
    mask[:, :10] = True
    assert psnr(img2, ref, mask=mask) == pytest.approx(40.0, abs=1e-9)
    assert psnr(img2, ref) == pytest.approx(10 * np.log10(3 / 1e-4), abs=1e-9)
    assert psnr(img2, ref, box=box_from_mask(mask)) == pytest.approx(40.0, abs=1e-9)
    assert psnr(ref, ref) == float("inf")
    with pytest.raises(ValueError):
        psnr(img, ref[:10])
    with pytest.raises(ValueError):
        psnr(img, ref, mask=np.zeros((20, 30), bool))


def ssim_pairs() -> tuple[np.ndarray, list[np.ndarray]]:
    a = fern(0)[:120, :160]
    noise = np.random.default_rng(0).normal(0, 0.05, a.shape)
    return a, [gaussian_filter(a, (1.2, 1.2, 0)), np.clip(a + noise, 0, 1), fern(1)[:120, :160]]


def test_ssim_matches_scipy_reference_on_real_images():
    a, pairs = ssim_pairs()
    for b in pairs:
        assert ssim(b, a) == pytest.approx(ssim_scipy(b, a), abs=1e-10)
    assert ssim(a, a) == pytest.approx(1.0, abs=1e-12)
    assert 0.0 < ssim(pairs[2], a) < ssim(pairs[0], a) < 1.0


def test_ssim_matches_skimage():
    skm = pytest.importorskip("skimage.metrics", reason="scikit-image (test-only oracle) not installed")
    a, pairs = ssim_pairs()
    for b in pairs:
        ref = skm.structural_similarity(b.astype(np.float64), a.astype(np.float64), gaussian_weights=True,
                                        sigma=1.5, use_sample_covariance=False, data_range=1.0, channel_axis=-1)
        assert ssim(b, a) == pytest.approx(ref, abs=1e-10)


def test_ssim_mask_and_box():
    a = fern(0)[:60, :80].astype(np.float64)
    b = a.copy()
    b[:, 40:] = 0.5  # right half destroyed
    mask = np.zeros(a.shape[:2], bool)
    mask[:, :30] = True  # centres ≥ 10 px from the change: their windows see identical pixels
    assert ssim(b, a, mask=mask) == pytest.approx(1.0, abs=1e-12)
    assert ssim(b, a) < 0.9
    assert ssim(b, a, box=(0, 0, 35, 60)) == pytest.approx(1.0, abs=1e-12)


def test_lpips_basic_properties():
    a = fern(0)[:96, :128]
    lp = Lpips("alex")
    assert lp.net == "alex"
    assert lp(a, a) == pytest.approx(0.0, abs=1e-7)
    blur1, blur3 = gaussian_filter(a, (1, 1, 0)), gaussian_filter(a, (3, 3, 0))
    assert 0 < lp(blur1, a) < lp(blur3, a)
    d = lp(np.stack([blur1, blur3]), np.stack([a, a]))
    assert d.shape == (2,) and d[0] == pytest.approx(lp(blur1, a), abs=1e-6)
    with pytest.raises(ValueError):
        lp(a[:20, :20], a[:20, :20])
    with pytest.raises(ValueError):
        Lpips("squeeze")


def _torch_lpips(net: str):
    """Reference ``lpips.LPIPS`` (linear layers from its wheel) with the bundled backbone converted to torch."""
    torch = pytest.importorskip("torch", reason="torch not installed: LPIPS reference check skipped")
    lpips = pytest.importorskip("lpips", reason="PyTorch lpips not installed: LPIPS reference check skipped")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = lpips.LPIPS(pretrained=True, net=net, pnet_rand=True, verbose=False).eval()
    params = load_lpips_params(net)
    backbone = params["AlexNet_0" if net == "alex" else "VGG16_0"]
    convs = [m for m in model.net.modules() if isinstance(m, torch.nn.Conv2d)]
    assert len(convs) == len(backbone)
    with torch.no_grad():
        for i, conv in enumerate(convs):  # flax (kh, kw, in, out) -> torch (out, in, kh, kw)
            kernel = np.ascontiguousarray(backbone[f"Conv_{i}"]["kernel"].transpose(3, 2, 0, 1))
            conv.weight.copy_(torch.from_numpy(kernel))
            conv.bias.copy_(torch.from_numpy(backbone[f"Conv_{i}"]["bias"]))

    def dist(x, y):
        t = lambda im: torch.from_numpy(np.ascontiguousarray(im, dtype=np.float32)).permute(2, 0, 1)[None]  # noqa: E731
        with torch.no_grad():
            return float(model(t(x), t(y), normalize=True))

    return dist


@pytest.mark.real
@pytest.mark.parametrize("net,crop", [("alex", None), ("vgg", (64, 48, 256, 208))])
def test_lpips_agrees_with_pytorch_lpips(net, crop):
    ref_dist = _torch_lpips(net)
    a, b = fern(0), fern(3)
    if crop is not None:  # VGG on a crop keeps the test fast
        x0, y0, x1, y1 = crop
        a, b = a[y0:y1, x0:x1], b[y0:y1, x0:x1]
    rng = np.random.default_rng(1)
    others = {
        "blur": gaussian_filter(a, (1.5, 1.5, 0)),
        "shift": np.roll(a, (3, 5), axis=(0, 1)),
        "noise": np.clip(a + rng.normal(0, 0.03, a.shape), 0, 1).astype(np.float32),
        "other_view": b,
    }
    lp = Lpips(net)
    for name, o in others.items():
        ours, theirs = lp(o, a), ref_dist(o, a)
        assert abs(ours - theirs) < 1e-4, (net, name, ours, theirs)
        assert theirs > 0.01, (name, theirs)  # a real, non-trivial distance was compared
