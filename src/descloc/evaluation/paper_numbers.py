"""The paper's published numbers: tables 1-8, transcribed as printed (docs/evaluation.md).

Source: the paper's LaTeX text, which is not shipped with the project
(tests/evaluation/test_paper_numbers.py checks every transcribed row against it where it is
available). Line numbers below are 1-based lines of that text. Values are transcribed exactly
as printed; floats drop only trailing zeros (``4.10`` is stored as ``4.1``). One typo is read
as intended: table 5's P 25 % position is printed ``0 .008 m`` (line 209) and stored as 0.008.

The comparison tables that set our results beside these are written by
:mod:`descloc.evaluation.paper_report`.
"""

from __future__ import annotations

from typing import Any

#: Columns of the paper's tables 1-7 (and of our table_all.csv), in the paper's order.
STAT_COLUMNS = ("median", "p25", "p50", "p75", "p90", "p95")
#: The two value rows of each of tables 1-7: position (m) and angle (deg).
ERRORS = ("position", "angle")

#: The paper's datasets in the order of its tables 1-7 (our config's names).
PAPER_DATASETS = (
    "southbuilding",
    "notredame",
    "shopfacade",
    "oldhospital",
    "heads",
    "fire",
    "pumpkin",
)
#: Datasets we run offline; the paper has no numbers for them.
OFFLINE_DATASETS = ("synthetic", "herzjesu25", "templering")


def _row(*values: float) -> dict[str, float]:
    assert len(values) == len(STAT_COLUMNS)
    return dict(zip(STAT_COLUMNS, values, strict=True))


# Tables 1-7. Each entry: table number; name; caption title (the caption's first sentence with
# its \cite removed, otherwise verbatim, including the paper's "the the"); the paper file lines
# of the table environment, of the two value rows and of the sentence stating how many queries
# were registered; position row (m) and angle row (deg) as (median, p25, p50, p75, p90, p95);
# registered / queries where the paper prints counts (None otherwise); all_registered where the
# text says every query was localized (then registered = queries if queries is printed).
PAPER_TABLES: dict[str, dict[str, Any]] = {
    # Table 1: lines 142-155 (values 149, 151); registration: line 294 ("register all the
    # images of the query set"; the query count is not printed, only "randomly selected 10%").
    "southbuilding": {
        "table": 1,
        "name": "South Building",
        "caption": "Median and percentile localization errors for the South Building dataset",
        "lines": {"table": (142, 155), "position": 149, "angle": 151, "registration": 294},
        "position": _row(0.12, 0.086, 0.12, 0.15, 0.21, 0.48),
        "angle": _row(0.61, 0.36, 0.61, 0.93, 1.26, 1.42),
        "registered": None,
        "queries": None,
        "all_registered": True,
    },
    # Table 2: lines 157-170 (values 164, 166); registration: line 297 ("successfully
    # registered 57 query images out of 72"; the table is over the registered images).
    "notredame": {
        "table": 2,
        "name": "Notre Dame",
        "caption": "Median and percentile localization errors for the Notre Dame dataset",
        "lines": {"table": (157, 170), "position": 164, "angle": 166, "registration": 297},
        "position": _row(4.04, 2.15, 4.04, 15.66, 33.59, 62.56),
        "angle": _row(4.10, 2.18, 4.10, 14.63, 27.60, 66.90),
        "registered": 57,
        "queries": 72,
        "all_registered": False,
    },
    # Table 3: lines 172-185 (values 179, 181); registration: line 300 ("The query set contains
    # 103 images ... successfully localized all the images in the query set").
    "shopfacade": {
        "table": 3,
        "name": "Shop Facade",
        "caption": (
            "Median and percentile localization errors for the Shop Facade dataset from the "
            "Cambridge Land Marks database"
        ),
        "lines": {"table": (172, 185), "position": 179, "angle": 181, "registration": 300},
        "position": _row(0.23, 0.09, 0.23, 1.73, 11.07, 17.31),
        "angle": _row(1.60, 0.67, 1.60, 15.08, 86.72, 127.28),
        "registered": 103,
        "queries": 103,
        "all_registered": True,
    },
    # Table 4: lines 187-200 (values 194, 196); registration: line 303 ("The query set contains
    # 182 images. We were able to localize all the images of the query set").
    "oldhospital": {
        "table": 4,
        "name": "Old Hospital",
        "caption": (
            "Median and percentile localization errors for the Old Hospital dataset from the "
            "Cambridge Land Marks database"
        ),
        "lines": {"table": (187, 200), "position": 194, "angle": 196, "registration": 303},
        "position": _row(0.65, 0.28, 0.65, 12.16, 34.42, 42.78),
        "angle": _row(1.14, 0.61, 1.14, 47.17, 105.30, 129.24),
        "registered": 182,
        "queries": 182,
        "all_registered": True,
    },
    # Table 5: lines 202-215 (values 209, 211; P25 position printed "0 .008 m"); registration:
    # line 309 ("successfully localized all the images in the query set"; no count printed).
    "heads": {
        "table": 5,
        "name": "Heads",
        "caption": (
            "Median and percentile localization errors for the Heads dataset from the the "
            "Seven Scenes RGBD database"
        ),
        "lines": {"table": (202, 215), "position": 209, "angle": 211, "registration": 309},
        "position": _row(0.01, 0.008, 0.01, 0.09, 0.67, 0.93),
        "angle": _row(1.82, 0.84, 1.82, 7.43, 100.48, 129.75),
        "registered": None,
        "queries": None,
        "all_registered": True,
    },
    # Table 6: lines 216-229 (values 223, 225); registration: line 313 ("We were able to
    # localize all the images in the query set"; no count printed).
    "fire": {
        "table": 6,
        "name": "Fire",
        "caption": (
            "Median and percentile localization errors for the Fire dataset from the the "
            "Seven Scenes RGBD database"
        ),
        "lines": {"table": (216, 229), "position": 223, "angle": 225, "registration": 313},
        "position": _row(0.02, 0.006, 0.02, 0.45, 1.06, 1.52),
        "angle": _row(1.56, 0.86, 1.56, 50.44, 147.05, 162.42),
        "registered": None,
        "queries": None,
        "all_registered": True,
    },
    # Table 7: lines 230-243 (values 237, 239); registration: line 316 ("successfully localized
    # all the images in the query set"; no count printed).
    "pumpkin": {
        "table": 7,
        "name": "Pumpkin",
        "caption": (
            "Median and percentile localization errors for the Pumpkin dataset from the the "
            "Seven Scenes RGBD database"
        ),
        "lines": {"table": (230, 243), "position": 237, "angle": 239, "registration": 316},
        "position": _row(0.01, 0.007, 0.01, 0.02, 1.93, 3.76),
        "angle": _row(0.66, 0.40, 0.66, 1.30, 131.23, 178.37),
        "registered": None,
        "queries": None,
        "all_registered": True,
    },
}

# Table 8 (label tab:comparison): lines 244-268; header rows 249 (method, venue) and 251 (type);
# value rows 255 (Shop Facade), 257 (Old Hospital), 259 (Heads), 261 (Fire), 263 (Pumpkin).
# Medians (position m, rotation deg) as printed ("4\degree" -> 4.0). The "Ours" column agrees
# with the medians of tables 3-7 (1.6 here is table 3's 1.60).
TABLE8_DATASETS = ("shopfacade", "oldhospital", "heads", "fire", "pumpkin")


def _medians(*per_dataset: tuple[float, float]) -> dict[str, tuple[float, float]]:
    """Table 8's (position, rotation) medians, one pair per dataset of TABLE8_DATASETS."""
    return dict(zip(TABLE8_DATASETS, per_dataset, strict=True))


# (method, venue, type, then the medians on Shop Facade, Old Hospital, Heads, Fire, Pumpkin)
_TABLE8_ROWS = (
    ("PoseNet", "ICCV'15", "Network-based",
     (1.46, 4.04), (2.31, 2.69), (0.29, 6.0), (0.47, 7.33), (0.47, 4.21)),
    ("Geom. Loss Net", "CVPR'17", "Network-based",
     (1.05, 4.0), (2.17, 2.9), (0.17, 13.0), (0.27, 11.3), (0.26, 4.8)),
    ("VLocNet", "ICRA'18", "Network-based",
     (0.59, 3.529), (1.07, 2.411), (0.05, 6.64), (0.04, 5.34), (0.04, 2.28)),
    ("DSAC", "CVPR'17", "Network + RANSAC",
     (0.09, 0.4), (0.33, 0.6), (0.03, 2.7), (0.04, 1.5), (0.05, 2.0)),
    ("Active Search", "TPAMI'17", "SfM-based",
     (0.12, 0.4), (0.44, 1.0), (0.02, 1.5), (0.03, 1.5), (0.08, 3.1)),
)  # fmt: skip

PAPER_TABLE8: dict[str, Any] = {
    "table": 8,
    "caption": (
        "Median errors for position and orientation estimation of our technique compared to "
        "other approaches on indoor and outdoor datasets"
    ),
    "lines": {
        "table": (244, 268),
        "header": (249, 251),
        **dict(zip(TABLE8_DATASETS, (255, 257, 259, 261, 263), strict=True)),
    },
    "datasets": TABLE8_DATASETS,
    "methods": {
        name: {"venue": venue, "type": kind, "medians": _medians(*medians)}
        for name, venue, kind, *medians in _TABLE8_ROWS
    },
    "paper": {
        "name": "Descriptor-Matcher (paper)",
        "type": "2D to 3D Descriptors Matching",
        "medians": _medians((0.23, 1.6), (0.65, 1.14), (0.01, 1.82), (0.02, 1.56), (0.01, 0.66)),
    },
}
