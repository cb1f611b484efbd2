"""Scanner hardware I/O: the Grbl stage over pyserial, cameras, the virtual controller on a
pseudo-terminal, and the scan session that ties them to core/scanning."""
