//! Formation templates, optimal formation state and assignment (thesis 4-4, 4-5-1).
