rule evaluate:
    input:
        poses=method_poses,
        split="results/{dataset}/dataset/split.csv",
        gt_poses=evaluated_ground_truth,  # a dataset without any stops the DAG, saying so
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
    benchmark:
        "benchmarks/evaluate/{dataset}.tsv"
    params:
        options=lambda wc: {"dataset": wc.dataset, "methods": dataset_methods(wc)},
    script:
        "../scripts/evaluate.py"


rule cumulative_errors:
    input:
        errors="results/{dataset}/errors.csv",
        meta="results/{dataset}/dataset/dataset.json",
    output:
        cumulative=report(
            "results/{dataset}/plots/cumulative_errors.png",
            caption="../report/cumulative_errors.rst",
            category="{dataset}",
        ),
    log:
        "logs/cumulative_errors/{dataset}.log",
    benchmark:
        "benchmarks/cumulative_errors/{dataset}.tsv"
    params:
        options=lambda wc: {"dataset": wc.dataset},
    script:
        "../scripts/cumulative_errors.py"


rule top_view:
    input:
        map="results/{dataset}/dense/map.ply",
        poses=method_poses,
        split="results/{dataset}/dataset/split.csv",
        gt_poses="results/{dataset}/dataset/gt_poses.csv",  # read where meta says it has any
        meta="results/{dataset}/dataset/dataset.json",
        model=model_input,
    output:
        top_view=report(
            "results/{dataset}/plots/top_view.png",
            caption="../report/top_view.rst",
            category="{dataset}",
        ),
    log:
        "logs/top_view/{dataset}.log",
    benchmark:
        "benchmarks/top_view/{dataset}.tsv"
    params:
        options=lambda wc: {"dataset": wc.dataset, "methods": dataset_methods(wc)},
    script:
        "../scripts/top_view.py"


rule paper_table:
    input:
        table_all=paper_table_input,
    output:
        out=multiext("results/paper/table{n}", ".csv", ".md", ".tex"),
    log:
        "logs/paper_table/table{n}.log",
    benchmark:
        "benchmarks/paper_table/table{n}.tsv"
    params:
        options=lambda wc: {
            "dataset": paper_dataset(wc.n),
            "recipe": methods.recipe(CFG.params(paper_dataset(wc.n))),
        },
    script:
        "../scripts/paper_table.py"


rule paper_table8:
    input:
        tables=expand("results/{dataset}/table_all.csv", dataset=TABLE8_DATASETS),
    output:
        out=multiext("results/paper/table8", ".csv", ".md", ".tex"),
    log:
        "logs/paper_table/table8.log",
    benchmark:
        "benchmarks/paper_table8/table8.tsv"
    params:
        options={
            "datasets": TABLE8_DATASETS,
            "recipes": {d: methods.recipe(CFG.params(d)) for d in TABLE8_DATASETS},
        },
    script:
        "../scripts/paper_table8.py"


rule offline_tables:
    input:
        tables=expand("results/{dataset}/table_all.csv", dataset=OFFLINE_DATASETS),
    output:
        out=expand("results/paper/offline.{ext}", ext=["csv", "md", "tex"]),
    log:
        "logs/paper_tables/offline.log",
    benchmark:
        "benchmarks/offline_tables/offline.tsv"
    params:
        options={
            "datasets": OFFLINE_DATASETS,
            "recipes": {d: methods.recipe(CFG.params(d)) for d in OFFLINE_DATASETS},
        },
    script:
        "../scripts/offline_tables.py"


rule localization_figure:
    input:
        unpack(figure_extra_inputs),
        map="results/{dataset}/dense/map.ply",
        poses="results/{dataset}/localize/descriptor_matcher/poses.csv",
        inliers=figure_inliers,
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
    benchmark:
        "benchmarks/localization_figure/{dataset}.tsv"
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
    benchmark:
        "benchmarks/view3d/{dataset}.tsv"
    params:
        options=lambda wc: {"dataset": wc.dataset, "methods": dataset_methods(wc)},
    script:
        "../scripts/view3d.py"
