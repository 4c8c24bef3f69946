import cv2
import numpy as np
import pytest

from dvs_core.camera import Camera
from dvs_core.world import SHAPES, TEXTURES, Renderer, load_texture, look_at, make_scene, reference_pose
from dvs_core.world.shapes import make_saddle
from dvs_core.world.textures import PHOTOS, TEXTURE_DIR


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_shapes_follow_the_object_frame(name):
    mesh = SHAPES[name](size=0.4, resolution=20)
    v = np.asarray(mesh.vertices)
    assert np.allclose(v[:, :2].min(axis=0), -0.2) and np.allclose(v[:, :2].max(axis=0), 0.2)
    assert abs(v[:, 2].mean()) < 1e-12  # mean surface z = 0
    assert np.all(mesh.face_normals[:, 2] < 0)  # facing −z, towards the reference camera
    uv = mesh.visual.uv
    assert uv.shape == (len(v), 2) and uv.min() >= 0 and uv.max() <= 1
    # texture row 0 (v = 1) at the top of the reference image (y = −size/2)
    assert np.allclose(uv[np.argmin(v[:, 1]), 1], 1.0)


def test_saddle_is_the_hyperbolic_paraboloid():
    mesh = make_saddle(size=0.5, curvature=2.0, resolution=10)
    x, y, z = np.asarray(mesh.vertices).T
    assert np.allclose(z, 2.0 * (x**2 - y**2), atol=1e-15)


def test_bad_shape_parameters_raise():
    with pytest.raises(ValueError, match="size"):
        SHAPES["plane"](size=-1.0)
    with pytest.raises(ValueError, match="radius"):
        SHAPES["sphere_cap"](size=0.5, curvature=5.0)
    with pytest.raises(ValueError, match="resolution"):
        SHAPES["saddle"](resolution=0)
    with pytest.raises(ValueError, match="unknown shape"):
        make_scene("teapot")


def test_textures_are_distinct_deterministic_and_multiscale():
    procedural = [name for name in TEXTURES if name not in PHOTOS]
    assert len(procedural) >= 3
    images = {name: load_texture(name) for name in procedural}
    for name, img in images.items():
        assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
        assert np.array_equal(img, TEXTURES[name]())  # deterministic
        grey = img.astype(float).mean(axis=2)
        # structure at fine (texel) and coarse (1/16 of the tile) scales
        fine = np.abs(np.diff(grey, axis=1)).mean()
        coarse = grey.reshape(16, 64, 16, 64).mean(axis=(1, 3)).std()
        print(f"{name}: fine gradient {fine:.1f}, coarse std {coarse:.1f}")
        assert fine > 2.0 and coarse > 3.0
    names = list(images)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert np.abs(images[a].astype(float) - images[b]).mean() > 10
    with pytest.raises(ValueError, match="unknown texture"):
        load_texture("no-such-texture")


def test_photos_are_shipped_small_licensed_and_textured():
    assert len(PHOTOS) >= 5 and set(PHOTOS) <= set(TEXTURES)
    licence_notes = (TEXTURE_DIR.parent / "README.md").read_text()
    greys = []
    for name in PHOTOS:
        (path,) = TEXTURE_DIR.glob(f"{name}.*")
        assert path.stat().st_size < 200_000
        assert f"`{name}` | {path.name} |" in licence_notes  # source and licence recorded
        img = load_texture(name)
        assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
        assert img.shape[0] == img.shape[1] >= 300
        grey = img.astype(float).mean(axis=2)
        # gradients at full resolution and at the 1/8 scale of a coarse pyramid level
        fine = np.abs(np.diff(grey, axis=1)).mean()
        eighth = cv2.resize(grey, (img.shape[1] // 8,) * 2, interpolation=cv2.INTER_AREA)
        coarse = np.abs(np.diff(eighth, axis=1)).mean()
        print(f"{name}: {img.shape[0]}², mean |gradient| {fine:.1f} at full size, {coarse:.1f} at 1/8")
        assert fine > 2.5 and coarse > 4.0
        greys.append(cv2.resize(grey, (64, 64), interpolation=cv2.INTER_AREA))
    for i in range(len(greys)):
        for j in range(i + 1, len(greys)):
            assert np.abs(greys[i] - greys[j]).mean() > 10


@pytest.mark.parametrize("name", ["coffee", "brick"])
def test_a_photo_renders_on_the_plane(name):
    """Seen square-on from the reference pose, the plane shows the photo, upright and unmirrored."""
    camera = Camera.centred(320, 240, 250.0)
    renderer = Renderer(make_scene("plane", texture=name, background=False), camera)
    frame = renderer.render(reference_pose(1.0))
    rows, cols = np.nonzero(frame.mask)
    crop = frame.image[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]
    tex = load_texture(name).astype(np.float32) @ np.float32([0.299, 0.587, 0.114])
    expected = cv2.resize(tex, crop.shape[::-1], interpolation=cv2.INTER_AREA)
    corr = np.corrcoef(crop[2:-2, 2:-2].ravel(), expected[2:-2, 2:-2].ravel())[0, 1]
    flipped = np.corrcoef(crop[2:-2, 2:-2].ravel(), expected[::-1, ::-1][2:-2, 2:-2].ravel())[0, 1]
    print(f"{name}: {crop.shape} px, correlation with the photo {corr:.3f} (rotated 180°: {flipped:.3f})")
    assert corr > 0.85 and flipped < 0.5  # brick: 4× minified mortar lines


def test_reference_pose_and_look_at_agree():
    T = reference_pose(1.2)
    assert np.allclose(T[:3, 3], [0, 0, -1.2]) and np.allclose(T[:3, :3], np.eye(3))
    assert np.allclose(look_at([0, 0, -1.2], [0, 0, 0]), T)
    L = look_at([0.3, -0.2, -1.0], [0, 0, 0])
    assert np.allclose(L[:3, 2], -L[:3, 3] / np.linalg.norm(L[:3, 3]))
    assert np.allclose(L[:3, :3].T @ L[:3, :3], np.eye(3)) and np.linalg.det(L[:3, :3]) > 0


def test_scene_has_object_then_background():
    scene = make_scene("saddle", background_distance=0.4)
    assert [o.name for o in scene.objects] == ["saddle", "background"]
    assert np.allclose(scene.objects[1].world_vertices()[:, 2], 0.4)
    assert len(make_scene("plane", background=False).objects) == 1
