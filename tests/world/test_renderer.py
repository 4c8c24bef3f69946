import numpy as np
import pytest
import trimesh

from dvs_core.camera import Camera
from dvs_core.geometry import make_pose, so3_exp
from dvs_core.world import Lighting, Renderer, Scene, SceneObject, make_scene
from dvs_core.world.shapes import make_plane


def _world_points(frame, pixels_flat):
    cam = frame.camera
    m = cam.backproject(cam.pixel_grid()[pixels_flat], frame.depth.ravel()[pixels_flat])
    return m @ frame.T_wc[:3, :3].T + frame.T_wc[:3, 3]


def _raycast_depth(renderer, T_wc, flat):
    """Reference depth by trimesh ray casting (embree) through the same pixel centres."""
    meshes = []
    for o in renderer.scene.objects:
        m = o.mesh.copy()
        m.apply_transform(o.T_wo)
        meshes.append(m)
    mesh = trimesh.util.concatenate(meshes)
    cam = renderer.camera
    dirs = cam.rays(cam.pixel_grid()[flat]) @ T_wc[:3, :3].T
    origins = np.tile(T_wc[:3, 3], (len(flat), 1))
    _, ray, loc = mesh.ray.intersects_id(origins, dirs, multiple_hits=False, return_locations=True)
    z = np.full(len(flat), np.inf)
    z[ray] = ((loc - T_wc[:3, 3]) @ T_wc[:3, :3])[:, 2]
    return z


def test_depth_back_projects_onto_the_analytic_saddle(saddle_renderer, T_moved):
    frame = saddle_renderer.render(T_moved)
    flat = np.flatnonzero(frame.mask.ravel())
    assert flat.size > 10000
    X = _world_points(frame, flat)
    err = np.abs(X[:, 2] - 1.5 * (X[:, 0] ** 2 - X[:, 1] ** 2))
    print(f"saddle: max |z - c(x²-y²)| = {err.max() * 1e6:.2f} µm over {flat.size} pixels")
    assert err.max() < 2e-5  # chord error of the 100×100 mesh (5 mm cells)
    assert np.all(np.abs(X[:, :2]) <= 0.25 + 1e-9)
    background = np.flatnonzero(~frame.mask.ravel())
    assert np.allclose(_world_points(frame, background)[:, 2], 0.3)


@pytest.mark.parametrize(
    "rotvec_deg, t, behind",
    [([4.0, -3.0, 8.0], [0.05, -0.04, -0.04], False), ([0.0, 70.0, 0.0], [-0.6, 0.0, 0.75], True)],
    ids=["moderate", "grazing-near-plane"],
)
def test_depth_matches_trimesh_ray_casting(saddle_renderer, T_ref, rotvec_deg, t, behind):
    T = T_ref @ make_pose(so3_exp(np.radians(rotvec_deg)), t)
    verts = np.concatenate([o.world_vertices() for o in saddle_renderer.scene.objects])
    z_cam = ((verts - T[:3, 3]) @ T[:3, :3])[:, 2]
    assert (z_cam.min() < 0) == behind  # some triangles straddle the near plane: clipping is exercised
    frame = saddle_renderer.render(T)
    flat = np.random.default_rng(1).choice(frame.depth.size, 400, replace=False)
    z_ray = _raycast_depth(saddle_renderer, T, flat)
    z = frame.depth.ravel()[flat]
    assert np.array_equal(np.isfinite(z), np.isfinite(z_ray))
    ok = np.isfinite(z)
    print(f"max |z - z_raycast| = {np.abs(z[ok] - z_ray[ok]).max():.2e} m on {ok.sum()} hits")
    assert np.allclose(z[ok], z_ray[ok], rtol=0, atol=1e-9)


def test_background_surrounds_the_object_and_mask_is_the_object(saddle_renderer, T_ref):
    frame = saddle_renderer.render(T_ref)
    assert np.all(np.isfinite(frame.depth)) and frame.image.min() >= 0
    assert frame.mask.sum() == np.sum(frame.depth < 1.0 + 0.2)  # object nearer than the background
    rows, cols = np.nonzero(frame.mask)  # 0.5 m at 1 m with α = 250: about 125 px wide, centred
    assert abs(cols.mean() - 159.5) < 1 and abs(rows.mean() - 119.5) < 1
    assert 115 < cols.max() - cols.min() < 135


def test_uniform_lighting_shows_the_texture_and_grey_is_the_weighted_sum(plane_renderer, T_ref):
    rgb = plane_renderer.render(T_ref, color=True, quantise=False).image
    grey = plane_renderer.render(T_ref, quantise=False).image
    assert rgb.shape == (240, 320, 3) and grey.shape == (240, 320) and grey.dtype == np.float32
    assert np.allclose(grey, rgb @ [0.299, 0.587, 0.114], atol=1e-3)
    # the texture's mean colour survives (only filtering, no shading)
    tex = plane_renderer.scene.objects[0].texture.reshape(-1, 3).mean(axis=0)
    frame_mask = plane_renderer.render(T_ref).mask
    assert np.allclose(rgb[frame_mask].mean(axis=0), tex, atol=6.0)
    assert np.array_equal(plane_renderer.render(T_ref, lighting=Lighting.uniform()).image,
                          plane_renderer.render(T_ref).image)


def test_supersampling_keeps_exact_depth_and_converges(camera, T_moved):
    scene = make_scene("saddle")
    frames = {k: Renderer(scene, camera, supersample=k).render(T_moved, quantise=False) for k in (1, 2, 4)}
    for k in (2, 4):
        assert np.array_equal(frames[1].depth, frames[k].depth)
        assert np.array_equal(frames[1].mask, frames[k].mask)
    d12 = np.abs(frames[1].image - frames[4].image).mean()
    d24 = np.abs(frames[2].image - frames[4].image).mean()
    print(f"mean |I_k - I_4|: k=1 {d12:.2f}, k=2 {d24:.2f} grey levels")
    assert d24 < 0.6 * d12


def test_bad_inputs_raise(saddle_renderer, camera):
    with pytest.raises(ValueError, match="4×4"):
        saddle_renderer.render(np.eye(3))
    with pytest.raises(ValueError, match="rotation"):
        saddle_renderer.render(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="noise_sigma"):
        saddle_renderer.render(np.eye(4), noise_sigma=-1.0)
    with pytest.raises(ValueError, match="supersample"):
        Renderer(make_scene("plane", background=False), camera, supersample=0)
    assert isinstance(camera, Camera)


def test_texture_orientation_on_screen_any_texture_size(camera, T_ref):
    """Texture row 0 / column 0 land at the top-left of the reference image (odd-sized texture)."""
    tex = np.zeros((203, 301, 3), np.uint8)
    tex[:101, :150] = (255, 0, 0)  # top-left quadrant red
    tex[101:, 150:] = (0, 0, 255)  # bottom-right quadrant blue
    scene = Scene([SceneObject(make_plane(0.5), tex, np.eye(4), "card")])
    img = Renderer(scene, camera).render(T_ref, color=True).image
    # the card spans u, v = 159.5 ± 62.5, 119.5 ± 62.5; sample well inside each quadrant
    assert np.allclose(img[90, 130], (255, 0, 0), atol=1) and np.allclose(img[150, 190], (0, 0, 255), atol=1)
    assert np.allclose(img[90, 190], 0, atol=1) and np.allclose(img[150, 130], 0, atol=1)
    row = img[90, :, 0]
    edge = np.flatnonzero(np.diff((row > 127).astype(int)) == -1)  # red → black across the card centre
    assert np.abs(edge - 159.5).min() < 1.5
