# expect: ?
