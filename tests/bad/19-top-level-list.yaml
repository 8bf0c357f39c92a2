# expect: ?
- name: paper-case-4
- robots: []
