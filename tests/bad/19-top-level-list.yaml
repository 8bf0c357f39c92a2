# expect: 2: the top level must be a mapping of keys (name:, robots:, ...), not a list
- name: paper-case-4
- robots: []
