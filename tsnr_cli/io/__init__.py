"""Result files: the schema of every dataset, the writer and the typed reader."""
