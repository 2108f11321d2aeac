"""Reference forms of compiled or optimised product code, kept only as test oracles."""
