rule evaluate:
    input:
        poses=method_poses,
        split="results/{dataset}/dataset/split.csv",
        gt_poses="results/{dataset}/dataset/gt_poses.csv",
        meta="results/{dataset}/dataset/dataset.json",
    output:
        errors="results/{dataset}/errors.csv",
        table=report(
            "results/{dataset}/table.csv",
            caption="../report/table.rst",
            category="{dataset}",
        ),
        table_all=report(
            "results/{dataset}/table_all.csv",
            caption="../report/table_all.rst",
            category="{dataset}",
        ),
    log:
        "logs/evaluate/{dataset}.log",
    params:
        options=lambda wc: {"dataset": wc.dataset, "methods": dataset_methods(wc)},
    script:
        "../scripts/evaluate.py"


rule plots:
    input:
        errors="results/{dataset}/errors.csv",
        map="results/{dataset}/dense/map.ply",
        poses=method_poses,
        split="results/{dataset}/dataset/split.csv",
        gt_poses="results/{dataset}/dataset/gt_poses.csv",
        meta="results/{dataset}/dataset/dataset.json",
    output:
        cumulative=report(
            "results/{dataset}/plots/cumulative_errors.png",
            caption="../report/cumulative_errors.rst",
            category="{dataset}",
        ),
        top_view=report(
            "results/{dataset}/plots/top_view.png",
            caption="../report/top_view.rst",
            category="{dataset}",
        ),
    log:
        "logs/plots/{dataset}.log",
    params:
        options=lambda wc: {"dataset": wc.dataset, "methods": dataset_methods(wc)},
    script:
        "../scripts/plots.py"


rule paper_tables:
    input:
        tables=expand("results/{dataset}/table_all.csv", dataset=PAPER_DATASETS),
    output:
        out=expand(
            "results/paper/table{n}.{ext}", n=range(1, 9), ext=["csv", "md", "tex"]
        ),
    log:
        "logs/paper_tables/paper.log",
    params:
        options={"datasets": PAPER_DATASETS},
    script:
        "../scripts/paper_tables.py"


rule offline_tables:
    input:
        tables=expand("results/{dataset}/table_all.csv", dataset=OFFLINE_DATASETS),
    output:
        out=expand("results/paper/offline.{ext}", ext=["csv", "md", "tex"]),
    log:
        "logs/paper_tables/offline.log",
    params:
        options={"datasets": OFFLINE_DATASETS},
    script:
        "../scripts/offline_tables.py"


rule localization_figure:
    input:
        unpack(refined_figure_input),
        map="results/{dataset}/dense/map.ply",
        poses="results/{dataset}/localize/descriptor_matcher/poses.csv",
        inliers=figure_inliers,
        errors="results/{dataset}/errors.csv",
        cameras="results/{dataset}/dataset/cameras.csv",
        images="results/{dataset}/dataset/images",
        meta="results/{dataset}/dataset/dataset.json",
        model=model_input,
    output:
        figure=report(
            "results/{dataset}/plots/localization.png",
            caption="../report/localization.rst",
            category="{dataset}",
        ),
    log:
        "logs/localization_figure/{dataset}.log",
    params:
        options=lambda wc: {"dataset": wc.dataset, "max_queries": 3},
    script:
        "../scripts/localization_figure.py"


rule view3d:
    input:
        map="results/{dataset}/dense/map.ply",
        poses=method_poses,
        split="results/{dataset}/dataset/split.csv",
        gt_poses="results/{dataset}/dataset/gt_poses.csv",
        meta="results/{dataset}/dataset/dataset.json",
        model=model_input,
        cameras="results/{dataset}/dataset/cameras.csv",
    output:
        view=report(
            "results/{dataset}/plots/view.html",
            caption="../report/view3d.rst",
            category="{dataset}",
        ),
    log:
        "logs/view3d/{dataset}.log",
    params:
        options=lambda wc: {"dataset": wc.dataset, "methods": dataset_methods(wc)},
    script:
        "../scripts/view3d.py"
