# expect: -: the file has no keys (only comments or blank lines); a scenario is a YAML mapping
