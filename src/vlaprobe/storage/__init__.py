"""Storage: the DAG's artifacts on disk. Parquet with page checksums (``parquet``), Arrow <-> NumPy
without pandas (``arrow``), atomic outputs (``atomic``), the column contracts between stages
(``contracts``), PNG frame cells (``frames``), identity records and their hashes (``identity``), where each
artifact lives (``layout``) and the per-episode journals that let a job resume (``journal``)."""
