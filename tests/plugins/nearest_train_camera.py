"""A fourth localization method, as another package would add one: installed with an entry
point of the group ``descloc.methods`` (tests/workflow/test_installed_method.py writes the
package's metadata), with no file of the project changed. Each query gets the pose of the
train camera whose photo is most like it: the cosine of the mean of its SIFT descriptors
against each train photo's (from the SfM database), an image-retrieval guess and nothing
more."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from descloc.localization.methods import SIFT_KEYS, Localizing, Method
from descloc.localization.results import QueryResult

NAME = "nearest_train_camera"


def _unit_mean(descriptors: np.ndarray) -> np.ndarray:
    v = np.asarray(descriptors, dtype=np.float64).mean(axis=0)
    return v / np.linalg.norm(v)


class NearestTrainCamera:
    """The train cameras' poses and their photos' mean descriptors."""

    def __init__(self, names: list[str], means: np.ndarray, poses: list) -> None:
        self.names, self.means, self.poses = names, means, poses

    def warm_up(self) -> None:
        pass

    def localize(self, name: str, features, camera) -> QueryResult:
        k = int(np.argmax(self.means @ _unit_mean(features.descriptors)))
        pose = self.poses[k]
        return QueryResult(name, True, pose.rotation.matrix(), pose.translation, matches=1,
                           reason=f"nearest train camera {self.names[k]}")  # fmt: skip


def build(files, options, threads: int) -> Localizing:
    import pycolmap

    from descloc.data import images_in, read_split
    from descloc.localization.localizers import baseline_localize_options
    from descloc.sfm.sift import read_database_features

    model = pycolmap.Reconstruction(str(files["model"]))
    train = set(images_in(read_split(Path(files["split"])), "train"))
    images = sorted((im.name, im) for im in model.images.values() if im.name in train)
    names = [n for n, _ in images]
    feats = read_database_features(Path(files["database"]), names)
    means = np.stack([_unit_mean(feats[n].descriptors) for n in names])
    poses = [im.cam_from_world() for _, im in images]
    opts = baseline_localize_options(options, threads=threads, seed=int(options["seed"]))
    return Localizing(NearestTrainCamera(names, means, poses), opts)


METHOD = Method(
    name=NAME,
    label="nearest train camera",
    files=lambda d, params: {"database": d.database},
    what={"database": "SfM database"},
    options=lambda params: {"sparse": {k: params["sparse"][k] for k in SIFT_KEYS}},
    build=build,
    kind="image retrieval",
)
