// The translation unit the fuzz build's precompiled headers are made from (CMakeLists.txt,
// giftprep_use_pch); it defines nothing.
