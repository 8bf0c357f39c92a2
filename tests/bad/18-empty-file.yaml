# expect: -: the file is empty; a scenario is a YAML mapping
