"""The MCAP log: its format (topics, names, the state schema), the writer and the reader."""
