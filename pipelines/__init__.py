"""The built-in pipelines, shipped as package data: ``cartpipe pipelines`` lists them."""
