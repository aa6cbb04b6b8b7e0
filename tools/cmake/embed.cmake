# Writes OUT, a C++ file defining `extern const char SYMBOL[]` holding the bytes of SRC.
# Hex-encoded so any byte (quotes, backslashes, ")" sequences) survives.
file(READ ${SRC} hex HEX)
string(REGEX REPLACE "([0-9a-f][0-9a-f])" "'\\\\x\\1'," body "${hex}")
file(WRITE ${OUT} "// Generated from ${SRC}; do not edit.\nextern const char ${SYMBOL}[];\nconst char ${SYMBOL}[] = {${body} '\\0'};\n")
