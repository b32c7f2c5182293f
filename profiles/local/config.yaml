# Snakemake profile for one machine (a workstation or one big cluster node): every core,
# most of the memory, jobs side by side where the DAG and their threads allow.
#   snakemake --profile profiles/local all_tables
#   snakemake --profile profiles/local --cores 8 --resources mem_mb=30000 all_tables
# Heavy rules take every core given (--cores) unless the config section `resources` says
# otherwise; Snakemake starts a job only when its threads and mem_mb fit.
cores: all
# resources:            # the most memory all running jobs may ask for together (MB): set it
#   mem_mb: 60000       # to this machine's, or jobs side by side can exhaust it
rerun-incomplete: true
keep-going: true
printshellcmds: false
