namespace mocha {}
