"""Each pose's marginal covariance: it grows where nothing in view fixes a direction (along a
featureless corridor), stays small where walls do, is written beside the TUM file and into the
run graph, and ``explain`` says where the pose was degenerate."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pyoxigraph as ox
import pytest
from test_localizer_posemoved import EAST, SOUTH, _wall
from test_localizer_posemoved import _drive as _horizon_drive
from test_localizer_synth import BEAMS, column, scan, wall

from bimloc import ontology
from bimloc.core.bag import Scan, Sensor, mount_from_pose
from bimloc.localizer.config import HorizonConfig, LocalizerConfig
from bimloc.localizer.covariance import principal, propagate, read_covariances, write_covariances
from bimloc.localizer.explain import explain
from bimloc.localizer.pipeline import Localizer
from bimloc.localizer.writeback import RunWriter
from bimloc.ontology.shacl import validate
from bimloc.query.store import EmbeddedStore


def _corridor() -> list:
    """A 2 m wide, 80 m long corridor; two pilasters near x = 4 are all that fixes x (two: had
    one stood elsewhere, the other would still say where the robot is)."""
    return [
        wall("s", 0, 0, 80, 0),
        wall("n", 80, 2, 0, 2),
        column("p", 4.0, 0.15, 0.15),
        column("q", 4.6, 1.85, 0.15),
    ]


@pytest.mark.filterwarnings("ignore:Parsing weird boolean")  # the broken copy, on purpose
def test_covariance_grows_along_a_featureless_corridor(tmp_path) -> None:
    feats = _corridor()
    sensor = Sensor(mount_from_pose(0, 0, 0), BEAMS[0], BEAMS[-1], 0.05, 8.0)
    store = EmbeddedStore(None)
    writer = RunWriter(store, "corr", tmp_path / "x.bag", "urn:storey", {})
    start = np.array([1.0, 1.0, 0.0])
    loc = Localizer(
        lambda x, y, r: feats, sensor, start, 1.2, LocalizerConfig(max_range=8.0), writer.keyframe
    )
    sig_along, sig_across = [], []
    for i, x in enumerate(np.arange(1.0, 25.0, 0.15)):
        pose = np.array([x, 1.0, 0.0])
        loc.step(Scan(i, 100.0 + i * 0.2, scan(feats, pose, sigma=0.005, seed=i, max_range=8.0), BEAMS, pose))
        cov = loc.covariance(pose)
        sig_along.append(np.sqrt(cov[0, 0]))
        sig_across.append(np.sqrt(cov[1, 1]))
    loc.finish()
    writer.finish({})
    sig_along, sig_across = np.array(sig_along), np.array(sig_across)
    at = np.arange(1.0, 25.0, 0.15)
    # the pilasters fix x while they are in view; beyond them only odometry carries x
    assert sig_along[(at > 2.5) & (at < 4)].max() < 0.05
    assert sig_along[-1] > 0.1 and sig_along[-1] > 3 * sig_along[(at > 2.5) & (at < 4)].max()
    assert np.all(np.diff(sig_along[at > 12]) > -1e-4)  # it only grows along the corridor
    assert sig_across.max() < 0.03  # the two walls fix y throughout
    report = explain(store, "corr")
    # degenerate: at the start (only the initial pose's 0.2 m until the pilasters are in view),
    # briefly between them (one alone fixes x),
    # then from some metres past them to the end
    start, *_, stretch = report["degenerate"]
    assert start["to"][0] < 3
    assert stretch["to"][0] > 24 and 6 < stretch["from"][0] < 15
    assert abs(np.cos(stretch["direction"])) > 0.99  # uncertain along x
    assert report["uncertainty"]["keyframes"] > 100
    # the run graph's pose estimates conform to their shape
    triples = store.construct(
        "CONSTRUCT { ?s ?p ?o } WHERE { GRAPH ?g { ?s ?p ?o } }",
        {"g": ox.NamedNode(ontology.run_graph("corr"))},
    )
    data = ox.serialize(triples, format=ox.RdfFormat.N_TRIPLES)
    assert data.count(ontology.POSE_ESTIMATE.encode()) > 100
    conforms, text = validate(data.decode())
    assert conforms, text
    broken = data.replace(b'#degenerate> "true"', b'#degenerate> "yes"', 1)
    assert broken != data and not validate(broken.decode())[0]


def test_covariance_file_round_trip_and_propagation(tmp_path) -> None:
    rng = np.random.default_rng(0)
    m = rng.normal(size=(5, 3, 3))
    covs = m @ m.transpose(0, 2, 1)
    t = 1.7e9 + np.arange(5) * 0.025
    write_covariances(tmp_path / "est.cov", t, covs)
    t2, c2 = read_covariances(tmp_path / "est.cov")
    assert np.allclose(t2, t) and np.allclose(c2, covs, rtol=1e-6)
    # moving 2 m ahead with a yaw sigma turns the yaw uncertainty into a lateral one
    p0 = np.diag([0.0, 0.0, 0.01**2])
    c = propagate(np.array([0.0, 0.0, np.pi / 2]), p0, np.array([2.0, 0.0, 0.0]), np.zeros(3))
    assert np.isclose(np.sqrt(c[0, 0]), 0.02) and np.isclose(c[1, 1], 0.0)
    sigma, direction, minor = principal(c)
    assert np.isclose(sigma, 0.02) and abs(np.sin(direction)) < 1e-6 and minor < 1e-9


def _drive(feats: list, redundancy: bool = True) -> np.ndarray:
    """Position sigmas (x, y) along a 5 m drive, a pose per detection (an 8 m sensor)."""
    sensor = Sensor(mount_from_pose(0, 0, 0), BEAMS[0], BEAMS[-1], 0.05, 8.0)
    cfg = LocalizerConfig(max_range=8.0, horizon=replace(HorizonConfig(), redundancy=redundancy))
    loc = Localizer(lambda x, y, r: feats, sensor, np.array([7.0, 1.0, 0.0]), 1.2, cfg)
    out = []
    for i, x in enumerate(np.arange(7.0, 12.0, 0.15)):
        pose = np.array([x, 1.0, 0.0])
        ranges = scan(feats, pose, sigma=0.005, seed=i, max_range=8.0)
        loc.step(Scan(i, 100.0 + i * 0.2, ranges, BEAMS, pose))
        out.append(np.sqrt(np.diag(loc.covariance(pose))[:2]))
    return np.array(out)


def test_a_direction_fixed_by_one_wall_alone_is_degenerate() -> None:
    # across the corridor only the south wall fixes y when the north one is glass: had it
    # moved, the pose would have moved with it, so the covariance must not be confident there
    south, end = wall("s", 0, 0, 30, 0), wall("e", 14, -1, 14, 3)
    one = _drive([south, wall("n", 30, 2, 0, 2, glass=True), end])
    two = _drive([south, wall("n", 30, 2, 0, 2), end])
    naive = _drive([south, wall("n", 30, 2, 0, 2, glass=True), end], redundancy=False)
    late = slice(10, None)  # once the initial pose's own uncertainty is gone
    assert one[late, 1].min() > 0.05  # y rests on the south wall alone
    assert two[late, 1].max() < 0.05  # two walls fix y: either alone would
    assert naive[late, 1].max() < 0.05  # the plain marginal trusts the wall's tolerance
    assert one[late, 0].max() > 0.05  # and x on the end wall alone, in every case


def _drive_asbuilt(map_feats: list, world: list, xs: np.ndarray, redundancy: bool = True):
    """Position errors and sigmas (x, y) along a drive localized against ``map_feats`` while the
    scans come from ``world`` (the building as built), a pose per detection (an 8 m sensor)."""
    sensor = Sensor(mount_from_pose(0, 0, 0), BEAMS[0], BEAMS[-1], 0.05, 8.0)
    cfg = LocalizerConfig(max_range=8.0, horizon=replace(HorizonConfig(), redundancy=redundancy))
    loc = Localizer(lambda x, y, r: map_feats, sensor, np.array([xs[0], 1.0, 0.0]), 1.2, cfg)
    err, sig = [], []
    for i, x in enumerate(xs):
        pose = np.array([x, 1.0, 0.0])
        ranges = scan(world, pose, sigma=0.005, seed=i, max_range=8.0)
        est = loc.step(Scan(i, 100.0 + i * 0.2, ranges, BEAMS, pose))
        err.append(np.abs(est[:2] - pose[:2]))
        sig.append(np.sqrt(np.diag(loc.covariance(pose))[:2]))
    return np.array(err), np.array(sig)


def test_covariance_is_not_confident_where_a_wall_that_left_the_view_moved() -> None:
    # a corridor whose north side is glass: across it, only the south wall's first 9 m fix y,
    # and that wall stands 0.15 m south of the model. The estimate follows it (nothing tells
    # "the pose moved" from "the wall moved"), and still has its y once the wall is behind and
    # only odometry carries y: the covariance must say so there too, not only while the wall is
    # in view (what the wall told the pose is still what the pose rests on)
    # the end wall fixes x and the heading beyond the south wall, not y
    others = [wall("n", 30, 2, 0, 2, glass=True), wall("e", 16, -1, 16, 3)]
    model = [wall("s", 0, 0, 9, 0), *others]
    built = [wall("s", 0, -0.15, 9, -0.15), *others]
    xs = np.arange(4.0, 15.0, 0.15)
    err, sig = _drive_asbuilt(model, built, xs)
    _, naive = _drive_asbuilt(model, built, xs, redundancy=False)
    beyond = xs > 10  # the south wall behind the forward-looking sensor: odometry carries y
    assert err[beyond, 1].min() > 0.08  # the pose followed the moved wall
    assert naive[beyond, 1].max() < 0.05  # the plain marginal is sure of it
    assert sig[beyond, 1].min() > 0.05  # the honest one is degenerate across the corridor
    big = err[:, 1] > 0.05
    assert big.sum() > 30 and np.all(sig[big, 1] > err[big, 1] / 3)  # wherever the error is large


def test_a_start_on_one_displaced_wall_is_as_uncertain_as_the_initial_pose() -> None:
    # from the start only the east wall fixes x, and it stands 0.27 m off: the pose follows
    # it, and without it x is known as well as the initial pose (0.2 m), however many poses
    # the horizon holds (odometry ties them into one: they are not a dozen references)
    def seen(truth: np.ndarray) -> list:
        return [_wall(truth, "east", EAST, (0.27, 0.0)), _wall(truth, "south", SOUTH)]

    pose, truth, _, cov = _horizon_drive([seen] * 12)
    assert abs(pose[0] - truth[0]) > 0.2  # the pose followed the wall
    assert np.sqrt(cov[0, 0]) > 0.18 and np.sqrt(cov[1, 1]) > 0.18
